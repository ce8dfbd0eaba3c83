"""Many runs as one job: ``python -m sqevo.study [key=value ...]`` (docs/study.md).

Study keys (the rest are ``train`` overrides that every run gets, e.g. ``budget=``,
``sim.duration=``, ``preset=``)::

    variants=[me2hk_s,mehk_c]   which variants (default: all four)
    envs=[flat]                 which arenas (default: flat and cracks)
    replicates=20               runs per variant and arena (default 20), seeds seed..seed+R-1
    seeds=[0,5,9]               explicit seeds instead of replicates
    out=DIR                     the study directory (default: runs/study-<UTC time>)
    resume=DIR                  continue a stopped study (no other keys)

A preset with a ``study:`` section (``preset=quick_study``) sets study keys too; keys on the
command line win. Exit status: 0 finished, 1 failed, 2 bad command line, 130 interrupted.
"""

from __future__ import annotations

import signal

if __name__ == "__main__":  # Ctrl-C while the libraries load: nothing to save, quit quietly
    signal.signal(signal.SIGINT, signal.SIG_DFL)

import logging
import sys
import time
from pathlib import Path
from typing import Any

import yaml

from sqevo import config
from sqevo.config import ConfigError
from sqevo.evo import checkpoint, designlog
from sqevo.evo.study import Study, StudyError, load_study, run_study
from sqevo.registry import ARENAS
from sqevo.sim import backends

log = logging.getLogger("sqevo.study")

STUDY_KEYS = ("variants", "envs", "replicates", "seeds")
DEFAULT_ENVS = ("flat", "cracks")
DEFAULT_REPLICATES = 20

USAGE = """\
usage: python -m sqevo.study [key=value ...]

Runs a study: every variant in every arena with every seed, the runs advancing together
(their simulations share batches). Writes one study directory.

  variants=[A,B]     {variants} (default: all)
  envs=[A,B]         {envs} (default: flat, cracks)
  replicates=N       runs per variant and arena (default 20): seeds seed .. seed+N-1
  seeds=[S,...]      explicit seeds instead of replicates
  out=DIR            the study directory (default: runs/study-<UTC time>)
  resume=DIR         continue a stopped study from every run's newest checkpoint
  key=value          any train override for every run: budget=600 sim.duration=20 ...
  preset=NAME        {presets}; quick_study also sets study keys

Ctrl-C (or SIGTERM) stops every run after its last finished job, with a checkpoint each; a
second Ctrl-C quits at once. Exit status: 0 finished, 1 failed, 2 bad command line, 130
interrupted.
"""


def usage() -> str:
    return USAGE.format(
        variants=config.variant_list(),
        envs=", ".join(ARENAS.names()),
        presets=", ".join(config.presets()),
    )


def _value(key: str, raw: str) -> Any:
    try:
        return yaml.safe_load(raw)
    except yaml.YAMLError:
        raise StudyError(f"{key}: cannot parse {raw!r}") from None


def _names(key: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise StudyError(f"{key}: got {value!r}; expected a list such as {key}=[a,b]")
    return tuple(value)


def parse(argv: list[str]) -> tuple[Study | None, Path | None, Path | None]:
    """``(study, out, resume)`` from the command line: a new study (and its directory, None
    for the default) or the directory to resume (study None). Raises StudyError/ConfigError."""
    keys: dict[str, Any] = {}
    preset_keys: dict[str, Any] = {}
    overrides: list[str] = []
    out = resume = None
    for item in argv:
        if "=" not in item:
            raise StudyError(f"argument {item!r} is not of the form key=value")
        key, raw = item.split("=", 1)
        if key in STUDY_KEYS:
            keys[key] = _value(key, raw)
        elif key == "out":
            out = Path(raw).expanduser()
        elif key == "resume":
            resume = Path(raw).expanduser()
        else:
            if key == "preset":  # its study section: defaults below the command line's keys
                preset_keys.update(config.preset_study_keys(raw))
            overrides.append(item)
    if resume is not None:
        if keys or overrides or out is not None:
            raise StudyError("resume=DIR takes no other keys (the study directory has them)")
        return None, None, resume
    if "seeds" in keys or "replicates" in keys:  # the command line's choice of seeds wins
        preset_keys.pop("seeds", None)
        preset_keys.pop("replicates", None)
    keys = {**preset_keys, **keys}
    base = config.load(overrides)  # bad overrides fail here, naming the key
    if "seeds" in keys and "replicates" in keys:
        raise StudyError("give replicates= or seeds=, not both")
    if "seeds" in keys:
        seeds_v = keys["seeds"]
        if not isinstance(seeds_v, list) or not all(isinstance(s, int) for s in seeds_v):
            raise StudyError(f"seeds: got {seeds_v!r}; expected a list of integers")
        seeds = tuple(seeds_v)
    else:
        n = keys.get("replicates", DEFAULT_REPLICATES)
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise StudyError(f"replicates: got {n!r}; must be an integer >= 1")
        seeds = tuple(range(base.seed, base.seed + n))
    variants = _names("variants", keys["variants"]) if "variants" in keys else config.variants()
    envs = _names("envs", keys["envs"]) if "envs" in keys else DEFAULT_ENVS
    # the runs' seeds are the study's; a seed= override only sets where they start
    overrides = [o for o in overrides if not o.startswith("seed=")]
    return Study(tuple(variants), envs, seeds, tuple(overrides)), out, None


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    logging.getLogger("sqevo").setLevel(logging.INFO)
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help", "help") for a in argv):
        sys.stdout.write(usage())
        return 0
    try:
        study, out, resume = parse(argv)
        if resume is not None:
            study = load_study(resume)
            study_dir = resume
        else:
            assert study is not None
            stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
            study_dir = out or Path(config.load(list(study.overrides)).out) / f"study-{stamp}"
        # the engine the runs simulate on is installed here (runs share all but variant,
        # arena and seed)
        backends.check_available(study.run_config(study.runs[0], study_dir))
    except ConfigError as err:  # StudyError included
        log.error("bad command line: %s", err)
        return 2
    try:
        run_study(study, study_dir, resume=resume is not None, hard_exit=True)
    except StudyError as err:
        log.error("bad command line: %s", err)
        return 2
    except KeyboardInterrupt:
        return 130
    except (checkpoint.CheckpointError, designlog.LogError) as err:
        log.error("cannot resume: %s", err)
        return 1
    log.info("study written to %s", study_dir)
    return 0


if __name__ == "__main__":
    from sqevo.train import exit_now

    status = main()
    if status == 130:
        exit_now(status)
    sys.exit(status)
