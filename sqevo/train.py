"""The main job: ``python -m sqevo.train [key=value ...]`` (SPEC §5, default ME²HK^S).

Overrides use the config syntax (``env=cracks``, ``variant=mehk_c``, ``budget=2000``,
``sim.dt=0.02``, ``evo.queue_size=256``; ``python -m sqevo.config`` lists every key). Bad
overrides fail at once with a message naming the key and the allowed values (exit status 2).

``resume=<run dir>`` continues an interrupted run from its newest good checkpoint, with the
config saved in the run directory; only ``budget`` may be changed on resume (to extend a run).

Exit status: 0 finished, 1 failed (e.g. no usable checkpoint), 2 bad command line, 130
interrupted (a checkpoint was written; the log says how to resume).
"""

from __future__ import annotations

import logging
import signal
import sys
from pathlib import Path

from sqevo import config
from sqevo.evo import checkpoint
from sqevo.evo.run import train

log = logging.getLogger("sqevo.train")


def _split_resume(argv: list[str]) -> tuple[Path | None, list[str]]:
    resume, rest = None, []
    for item in argv:
        if item.startswith("resume="):
            resume = Path(item.split("=", 1)[1]).expanduser()
        else:
            rest.append(item)
    return resume, rest


def _resume_config(run_dir: Path, overrides: list[str]) -> config.Config:
    saved_path = run_dir / "config.yaml"
    if not saved_path.is_file():
        raise config.ConfigError(f"resume: {run_dir} has no config.yaml (not a run directory?)")
    saved = config.loads(saved_path.read_text())
    cfg = config.load([f"config={saved_path}", *overrides])
    differing = [k for k in checkpoint.differing_keys(saved, cfg) if k != "budget"]
    if differing:
        saved_d, new_d = config.to_dict(saved), config.to_dict(cfg)

        def get(d, key):
            for part in key.split("."):
                d = d[part]
            return d

        details = ", ".join(f"{k} ({get(saved_d, k)!r} -> {get(new_d, k)!r})" for k in differing)
        raise config.ConfigError(
            f"resume: the overrides change the run's config in {details}; only budget may "
            "differ on resume (start a new run to change anything else)"
        )
    return cfg


def _sigterm(signum, frame):  # a scheduler's kill: stop like Ctrl-C, checkpoint first
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    # sqevo's own messages at INFO; other libraries' (JAX, MJX) only from WARNING
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    logging.getLogger("sqevo").setLevel(logging.INFO)
    argv = sys.argv[1:] if argv is None else argv
    try:
        resume, overrides = _split_resume(argv)
        cfg = _resume_config(resume, overrides) if resume else config.load(overrides)
    except config.ConfigError as err:
        log.error("bad override: %s", err)
        return 2
    log.info(
        "sqevo.train: variant %s, env %s, budget %d, seed %d",
        config.variant_of(cfg),
        cfg.env,
        cfg.budget,
        cfg.seed,
    )
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        train(cfg, run_dir=resume, resume=resume is not None)
    except KeyboardInterrupt:
        return 130
    except checkpoint.CheckpointError as err:
        log.error("cannot resume: %s", err)
        return 1
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
