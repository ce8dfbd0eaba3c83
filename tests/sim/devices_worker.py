"""Subprocess body of tests/sim/test_devices.py (device counts are fixed when JAX starts).

    python -m tests.sim.devices_worker OUT.npz [--devices 1 4] [--evolve 1 4]
    python -m tests.sim.devices_worker OUT.npz --coordinator HOST:PORT --processes 2 --rank R \
        [--morphs SINGLE.npz]

Evaluates one fixed batch of random robots with the MJX backend for each ``--devices`` count
(and for those listed after ``--evolve``, a short MAP-Elites run), writing every result to OUT.npz
under ``<what>_<devices>_<field>``, and the evaluated morphologies under ``morph_<field>``. With
``--coordinator``, joins the other processes through ``jax.distributed`` first and uses every
device of every process; ``--morphs`` evaluates the morphologies another worker wrote instead
of drawing and decoding them again (the processes would each compile the draw and the decode,
≈ 10 s a process on two cores, to rebuild the same robots). The robots are one queue of the
evolution's design space, drawn and decoded by the loop's own programs, so the evaluation and the
evolution compile one draw and one decode between them.
"""

from __future__ import annotations

import argparse
import dataclasses

import jax
import numpy as np

from sqevo import config, encoders, sim
from sqevo.evo import Evolution, SimEvaluator, loop
from sqevo.sim import devices
from tests.evo.common import TEST_GRID

BASE = [
    "sim.backend=mjx",
    "sim.duration=0.5",
    "sim.batch_sizes=[6]",  # 6 rows: padded to 8 on four devices
    "grid.max_components=2",
    # every design in one 2-slot bucket: one rollout program per device count serves the
    # evaluation and the evolution (a bucket per component count compiled 2-3 times as many)
    "sim.component_buckets=[2]",
    "budget=8",
    "evo.queue_size=4",
    "evo.checkpoint_every=1000",
    TEST_GRID,
]
KEY = 3  # draws robots of 0 and 2 components (tests/sim/test_devices.py checks it)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--devices", nargs="+", default=["all"])
    parser.add_argument("--evolve", nargs="*", default=[], help="device counts to evolve on")
    parser.add_argument("--coordinator", default="")
    parser.add_argument("--processes", type=int, default=1)
    parser.add_argument("--rank", type=int, default=0)
    parser.add_argument("--cache", default="")
    parser.add_argument("--morphs", default="", help="an OUT.npz of a worker run to evaluate")
    args = parser.parse_args()
    dist = [
        f"dist.coordinator={args.coordinator}",
        f"dist.num_processes={args.processes}",
        f"dist.process_id={args.rank}",
    ]
    devices.initialize(config.load([*BASE, *dist]))
    results = {"device_count": jax.device_count(), "process_count": jax.process_count()}
    # the loop's draw and decode for this design space and queue (evo.queue_size robots), the
    # programs the evolution below runs
    ops = loop._ops(config.load(BASE))
    draw = lambda: ops["decode"](ops["random_designs"](jax.random.key(KEY)))  # noqa: E731
    fields = [f.name for f in dataclasses.fields(encoders.Morphology)]
    if args.morphs:
        # rebuilt from its fields: neither traced nor compiled here
        with np.load(args.morphs) as z:
            morphs = encoders.Morphology(**{f: z[f"morph_{f}"] for f in fields})
    else:
        morphs = draw()
    results.update({f"morph_{f}": np.asarray(getattr(morphs, f)) for f in fields})
    for n in args.devices:
        cfg = config.load([*BASE, *dist, f"sim.devices={n}", f"cache_dir={args.cache}"])
        res = sim.evaluate(morphs, "flat", jax.random.key(1), cfg, trajectory=True)
        for field in ("score", "visited", "unstable", "trajectory"):
            results[f"eval_{n}_{field}"] = np.asarray(getattr(res, field))
        results[f"eval_{n}_components"] = np.asarray(sim.bucket_sizes(morphs.comp_type))
        results[f"eval_{n}_mesh"] = devices.robot_mesh(cfg).size
        if n in args.evolve:
            state = Evolution(cfg, SimEvaluator(cfg)).run()
            archive = state.container
            results[f"evo_{n}_fitness"] = np.asarray(archive.fitness)
            results[f"evo_{n}_evaluated"] = state.evaluated
    np.savez(args.out, **results)


if __name__ == "__main__":
    main()
