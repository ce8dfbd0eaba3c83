"""The main job: ``python -m sqevo.train [key=value ...]`` (docs/paper.md §5, default ME²HK^S).

Overrides use the config syntax (``env=cracks``, ``variant=mehk_c``, ``budget=2000``,
``sim.dt=0.025``, ``evo.queue_size=256``; ``python -m sqevo.config`` lists every key). Bad
overrides fail at once with a message naming the key and the allowed values (exit status 2).

``resume=<run dir>`` continues an interrupted run from its newest good checkpoint, with the
config saved in the run directory; only ``budget`` (to extend a run), ``sim.devices``,
``sim.dispatch_thread`` and ``dist.*`` may be changed on resume (``checkpoint.RESUMABLE``).

Several hosts: start one process per host with the same overrides plus
``dist.coordinator=HOST0:PORT dist.num_processes=N dist.process_id=I`` (docs/simulation.md).
Every process runs the same loop and each bucket is split over every process's GPUs; process 0
writes the run directory, the others work in a temporary copy that is deleted at the end.

Ctrl-C or SIGTERM stops the run after the last finished job (the job in flight is cancelled)
and writes a checkpoint; a second Ctrl-C ends the process at once, even inside a compile
(checkpoints, ``config.yaml``, ``summary.json`` and the metrics are replaced atomically, so
what a resume reads is never torn). ``--help`` prints the usage.

Exit status: 0 finished, 1 failed (e.g. no usable checkpoint), 2 bad command line, 130
interrupted (a checkpoint was written; the log says how to resume).
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # Ctrl-C while the libraries load: nothing to save, quit quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)

import logging
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import jax

from sqevo import config
from sqevo.evo import checkpoint, designlog
from sqevo.evo.run import train
from sqevo.sim import backends, devices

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
    saved = config.loads(saved_path.read_text(), str(saved_path))
    cfg = config.load([f"config={saved_path}", *overrides])
    differing = [
        k for k in checkpoint.differing_keys(saved, cfg) if not checkpoint.resumable_change(k)
    ]
    if differing:
        saved_d, new_d = config.to_dict(saved), config.to_dict(cfg)

        def get(d: Any, key: str) -> Any:
            for part in key.split("."):
                d = d[part]
            return d

        details = ", ".join(f"{k} ({get(saved_d, k)!r} -> {get(new_d, k)!r})" for k in differing)
        raise config.ConfigError(
            f"resume: the overrides change the run's config in {details}; only "
            f"{', '.join(checkpoint.RESUMABLE)} may differ on resume (start a new run to change "
            "anything else)"
        )
    return cfg


USAGE = """\
usage: python -m sqevo.train [key=value ...]

Runs one evolution run (default: ME2HK^S, the paper's protocol: 10,000 designs x 20
simulated minutes) and writes it to a new directory under out= (default runs/).

  key=value          any config key, dotted: env=cracks budget=2000 sim.duration=60
                     evo.queue_size=256 sim.backend=mujoco ... (YAML values: lists as [1,2])
  variant=NAME       {variants}
  preset=NAME        {presets} (several compose, in order)
  config=PATH        a YAML file of keys, e.g. a run's config.yaml
  resume=RUN_DIR     continue an interrupted run from its newest checkpoint (only
                     {resumable} may change)

Every key with its default and meaning: python -m sqevo.config
Ctrl-C (or SIGTERM) stops after the last finished job and writes a checkpoint; a second
Ctrl-C quits at once. Exit status: 0 finished, 1 failed, 2 bad command line, 130 interrupted.
"""


def usage() -> str:
    """The text of ``--help``."""
    return USAGE.format(
        variants=config.variant_list(),
        resumable=", ".join(checkpoint.RESUMABLE),
        presets=", ".join(config.presets()),
    )


def main(argv: list[str] | None = None) -> int:
    # sqevo's own messages at INFO; other libraries' (JAX, MJX) only from WARNING
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    logging.getLogger("sqevo").setLevel(logging.INFO)
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        sys.stdout.write(usage())
        return 0
    try:
        return _main(argv)
    except KeyboardInterrupt:  # before the run started (train() handles its own)
        log.warning("interrupted before the run started; nothing was written")
        return 130


def _main(argv: list[str]) -> int:
    try:
        resume, overrides = _split_resume(argv)
        cfg = _resume_config(resume, overrides) if resume else config.load(overrides)
    except config.ConfigError as err:
        log.error("bad command line: %s", err)
        return 2
    try:
        devices.initialize(cfg)
        backends.check_available(cfg)  # after joining: it may look at JAX's devices
    except config.ConfigError as err:
        log.error("bad command line: %s", err)
        return 2
    log.info(
        "sqevo.train: variant %s, env %s, budget %d, seed %d",
        config.variant_of(cfg),
        cfg.env,
        cfg.budget,
        cfg.seed,
    )
    scratch = None
    run_dir = resume
    if jax.process_index() > 0:  # same state as process 0, which alone keeps the outputs
        scratch = Path(tempfile.mkdtemp(prefix=f"sqevo-process{jax.process_index()}-"))
        run_dir = scratch / "run"
        if resume:
            shutil.copytree(resume, run_dir)
        logging.getLogger("sqevo").setLevel(logging.WARNING)
    try:
        train(cfg, run_dir=run_dir, resume=resume is not None, hard_exit=True)
    except KeyboardInterrupt:
        return 130
    except (checkpoint.CheckpointError, designlog.LogError) as err:
        log.error("cannot resume: %s", err)
        return 1
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    return 0


def exit_now(code: int) -> None:
    """Ends the process with ``code`` without waiting for work nobody will read.

    After an interrupt an abandoned MJX rollout may still run on the device, and interpreter
    shutdown would wait for it (and for any worker thread); everything the run keeps is already
    on disk, so flush the logs and leave.
    """
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    status = main()
    if status == 130:
        exit_now(status)
    sys.exit(status)
