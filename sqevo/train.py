"""The main job: ``python -m sqevo.train [key=value ...]`` (SPEC §5, default ME²HK^S).

Overrides use the config syntax (``env=cracks``, ``variant=mehk_c``, ``budget=2000``,
``sim.dt=0.02``; ``python -m sqevo.config`` lists every key). Bad overrides fail at once with a
message naming the key and the allowed values.
"""

from __future__ import annotations

import logging
import sys

from sqevo import config

log = logging.getLogger("sqevo.train")

# What the main job still lacks, by capability; emptied as the pieces land.
MISSING = ("evolution loop (AME / MAP-Elites containers, checkpoints, metrics, outputs)",)


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    argv = sys.argv[1:] if argv is None else argv
    try:
        cfg = config.load(argv)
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
    if MISSING:
        log.error(
            "sqevo.train cannot run yet: these parts are not implemented: %s. "
            "Nothing was evaluated and no result was written.",
            "; ".join(MISSING),
        )
        return 1
    return 0  # pragma: no cover - reached once MISSING is empty


if __name__ == "__main__":
    sys.exit(main())
