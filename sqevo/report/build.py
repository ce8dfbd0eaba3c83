"""The report of a study directory: the paper's table, its claims checked, every figure, as
``report.md`` (figures beside it) and one self-contained ``report.html`` (figures embedded)."""

from __future__ import annotations

import base64
import dataclasses
import html
import itertools
import json
import logging
import math
from pathlib import Path
from typing import Any

import jax
import numpy as np

from sqevo import config, sim
from sqevo.config import Config, ConfigError
from sqevo.evo import designlog
from sqevo.evo.loop import decode_rows
from sqevo.report import figures, render, stats
from sqevo.report.data import RunData, StudyData, load
from sqevo.sim import backends
from sqevo.sim.arena import top_view

__all__ = ["Claim", "Replay", "build_report", "claims", "replay_best", "replay_lines", "table"]

log = logging.getLogger("sqevo.report")

METRICS = ("coverage", "qd_score", "max_fitness")


def _values(runs: list[RunData], metric: str) -> list[float]:
    return [float(r.summary[metric]) for r in runs]


def table(data: StudyData) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """(rows, comparisons): per arena and variant the mean | std of each metric over the
    replicates and n; per arena and metric every pair of variants compared."""
    rows, comps = [], []
    for env in data.envs:
        for v in data.variants:
            runs = data.group(env, v)
            row: dict[str, Any] = {"env": env, "variant": v, "n": len(runs)}
            for m in METRICS:
                row[m] = stats.mean_std(_values(runs, m))
            rows.append(row)
        for m in METRICS:
            for a, b in itertools.combinations(data.variants, 2):
                c = stats.compare(_values(data.group(env, a), m), _values(data.group(env, b), m))
                comps.append({"env": env, "metric": m, "a": a, "b": b, "cmp": c})
    return rows, comps


@dataclasses.dataclass(frozen=True)
class Claim:
    text: str
    verdict: str  # "held", "not held", "not testable at this n"
    evidence: str


def _better(data: StudyData, env: str, a: str, b: str, metric: str) -> tuple[str, str]:
    """Whether ``a`` beats ``b`` on ``metric`` in ``env``: a verdict and its evidence."""
    xa, xb = _values(data.group(env, a), metric), _values(data.group(env, b), metric)
    c = stats.compare(xa, xb)
    ev = (
        f"{figures.label(a)} {np.mean(xa) if xa else math.nan:.4g} vs {figures.label(b)} "
        f"{np.mean(xb) if xb else math.nan:.4g}, p = {c.p:.3g}, δ = {c.delta:+.2f}"
    )
    if not xa or not xb:
        return "not testable at this n", ev + " (a group is empty)"
    if not c.testable:
        # out of the paper's reach: say whether the data lean the claim's way at p < 0.05
        lean = (
            "for"
            if c.delta > 0 and c.p < 0.05
            else "against"
            if c.delta < 0 and c.p < 0.05
            else "neither way"
        )
        return "not testable at this n", ev + f" [{lean}]"
    return ("held" if c.significant and c.delta > 0 else "not held"), ev


def _all(verdicts: list[tuple[str, str]]) -> tuple[str, str]:
    kinds = {v for v, _ in verdicts}
    note = ""
    if "not testable at this n" in kinds:
        n = len(verdicts)
        lean = sum(e.endswith("[for]") for _, e in verdicts)
        against = sum(e.endswith("[against]") for _, e in verdicts)
        note = (
            f"At this n no comparison can reach p < {stats.ALPHA}; at p < 0.05, {lean} of {n} "
            f"comparisons favour the claim and {against} go against it. "
        )
    verdict = (
        "not held"
        if "not held" in kinds
        else "not testable at this n"
        if "not testable at this n" in kinds
        else "held"
    )
    return verdict, note + "; ".join(e for _, e in verdicts)


def claims(data: StudyData) -> list[Claim]:
    """The paper's qualitative claims (docs/paper.md §7), each decided from the data: a claim
    that one variant beats another needs p < 0.001 (the paper's level) and δ > 0 in every
    arena; where that p is out of reach at this n the claim is not testable."""
    out = []
    v = set(data.variants)

    def better_all(pairs: list[tuple[str, str]], metrics: tuple[str, ...]) -> tuple[str, str]:
        verdicts = []
        for env in data.envs:
            for m in metrics:
                for a, b in pairs:
                    verdict, evidence = _better(data, env, a, b, m)
                    verdicts.append((verdict, f"{env} {m}: {evidence}"))
        return _all(verdicts)

    if {"me2hk_s"} <= v and len(v) > 1:
        others = [(("me2hk_s"), o) for o in data.variants if o != "me2hk_s"]
        out.append(
            Claim(
                "ME²HK^S has the highest coverage and QD score in every arena",
                *better_all(others, ("coverage", "qd_score")),
            )
        )
    pairs = [(a, b) for a, b in (("me2hk_s", "me2hk_c"), ("mehk_s", "mehk_c")) if {a, b} <= v]
    if pairs:
        out.append(
            Claim(
                "the superquadric chassis beats the CPPN chassis (coverage, QD score), "
                "with and without MAP-Elites",
                *better_all(pairs, ("coverage", "qd_score")),
            )
        )
    pairs = [(a, b) for a, b in (("me2hk_s", "mehk_s"), ("me2hk_c", "mehk_c")) if {a, b} <= v]
    if pairs:
        out.append(
            Claim(
                "MAP-Elites beats AME with either chassis encoding (coverage, QD score)",
                *better_all(pairs, ("coverage", "qd_score")),
            )
        )
    # max fitness about the same: no pair differs with a large effect
    ev, differing = [], []
    for env in data.envs:
        for a, b in itertools.combinations(data.variants, 2):
            c = stats.compare(
                _values(data.group(env, a), "max_fitness"),
                _values(data.group(env, b), "max_fitness"),
            )
            if c.significant or c.large:
                differing.append(
                    f"{env}: {figures.label(a)} vs {figures.label(b)} δ = {c.delta:+.2f}"
                )
    if data.runs:
        ev.append("large or significant differences: " + ("; ".join(differing) or "none"))
        out.append(
            Claim(
                "max fitness is about the same for all variants",
                "not held" if differing else "held",
                " ".join(ev),
            )
        )
    # what the best robots are made of
    for env, text, test in (
        (
            "flat",
            "the best flat-arena robots mostly have wheels and at most one limb",
            lambda w, l: (w >= 1) & (l <= 1),
        ),
        (
            "cracks",
            "the best cracks-arena robots mostly have one to three limbs",
            lambda w, l: (l >= 1) & (l <= 3),
        ),
    ):
        if env not in data.envs or not data.runs:
            continue
        total = np.zeros((9, 9), int)
        for var in data.variants:
            total += figures.top_share(data, env, var)
        w, l = np.meshgrid(np.arange(9), np.arange(9), indexing="ij")
        share = float(total[test(w, l)].sum() / max(total.sum(), 1))
        out.append(
            Claim(
                text,
                "held" if share > 0.5 else "not held",
                f"{share:.0%} of the top 1% of all designs ({int(total.sum())})",
            )
        )
    return out


@dataclasses.dataclass(frozen=True)
class Replay:
    """The best design of a variant in an arena, re-simulated with its logged noise."""

    run: str
    env: str
    design: int
    logged: float
    replayed: float
    trajectory: np.ndarray  # float32 [P, 2]
    morph: Any  # the unbatched Morphology


def _ran_on_cpu(run: RunData) -> bool:
    return str(run.summary.get("device", "cpu")).startswith("cpu")


def engine_of(run: RunData) -> str:
    """The backend ``run`` was simulated on: its config's, or what ``sim.backend=auto``
    resolved to where it ran (its summary's ``backend``; from its ``device`` for summaries
    written before that was recorded), so a run from a GPU is not replayed on the C engine of
    the machine that builds the report."""
    if run.cfg.sim.backend != "auto":
        return run.cfg.sim.backend
    if engine := run.summary.get("backend"):
        return str(engine)
    return "mujoco" if _ran_on_cpu(run) else "mjx"


def ran_elsewhere(run: RunData) -> bool:
    """Whether ``run`` ran on another kind of device than this process's (a CPU against a GPU
    or TPU), from its summary's ``device``."""
    return _ran_on_cpu(run) != (jax.default_backend() == "cpu")


def replay_config(run: RunData, trajectory_every: float = 0.1) -> Config:
    """The config a replay of one of ``run``'s designs runs under: the run's own, on the
    engine it ran on, recording the path."""
    changes: dict[str, Any] = {
        "sim.trajectory_every": trajectory_every,
        "sim.backend": engine_of(run),
    }
    if ran_elsewhere(run):
        # an MJX evaluation replays exactly only on the kind of device it ran on, padded to
        # the same batch; elsewhere the padding buys nothing, and a GPU run's batch of 8192
        # robots on a CPU would take hours for one design
        changes["sim.batch_sizes"] = (1,)
    return config.replace(run.cfg, changes)


def replay_best(run: RunData, trajectory_every: float = 0.1) -> Replay:
    """Rebuilds the fittest logged design of ``run`` and simulates it again with its key for
    the run's whole duration, under the run's own config (its engine and physics), returning
    its path and both scores."""
    log_ = run.log
    top = int(np.argmax(log_["fitness"]))
    g = designlog.genomes(log_, run.example_genome(), np.array([top]))
    morphs = decode_rows(run.cfg, g)
    cfg = replay_config(run, trajectory_every)
    key = designlog.eval_key(run.cfg, int(log_["id"][top]))
    res = sim.evaluate(morphs, run.cfg.env, key[None], cfg, trajectory=True)
    assert res.trajectory is not None  # asked for
    return Replay(
        run.entry.name,
        run.entry.env,
        int(log_["id"][top]),
        float(log_["fitness"][top]),
        float(res.score[0]),
        np.asarray(res.trajectory[0]),
        jax.tree.map(lambda a: a[0], morphs),
    )


def replay_lines(replayed: list[Replay]) -> list[str]:
    """The report's lines on its replays: each one's logged and replayed score, and, when any
    two differ, why the paths and pictures may not show the logged evaluation."""
    if not replayed:
        return []
    lines = [
        "",
        "Replays (the best design of each variant, rebuilt from the design log and "
        "re-simulated with its logged key):",
        "",
    ]
    lines += [
        f"- `{r.run}` design {r.design}: logged {r.logged:.4f}, replayed {r.replayed:.4f}"
        for r in replayed
    ]
    if differ := [r for r in replayed if r.replayed != r.logged]:
        lines += [
            "",
            f"{len(differ)} of {len(replayed)} replays differ from the logged score. The C "
            "engine replays a design exactly; an MJX evaluation can be replayed exactly only "
            "on the same kind of device at the same batch size, since float32 rounding differs "
            "between devices and programs and the closed loop amplifies it over a long "
            "evaluation. The paths and pictures show the replay, not the logged evaluation.",
        ]
    return lines


def _best_run(runs: list[RunData]) -> RunData | None:
    return max(runs, key=lambda r: r.summary["max_fitness"], default=None)


def build_report(study_dir: Path, out: Path | None = None, replays: bool = True) -> Path:
    """Writes the report of a study directory to ``out`` (default ``<study>/report``);
    returns the path of ``report.html``. Missing runs are reported by name; figures that
    cannot be made here (no OpenGL for the pictures) are listed with the reason."""
    data = load(Path(study_dir))
    out = Path(out) if out is not None else Path(study_dir) / "report"
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    made: list[tuple[str, Path]] = []  # (caption, png)
    skipped: list[tuple[str, str]] = []

    def add(caption: str, paths: list[Path]) -> None:
        made.append((caption, paths[0]))

    for m in METRICS:
        add(
            f"{figures.METRICS[m]} against designs evaluated (median, interquartile band)",
            figures.curves(data, m, fig_dir / f"curve_{m}"),
        )
    add(
        "coverage against max fitness, one point per replicate",
        figures.coverage_vs_fitness(data, fig_dir / "coverage_vs_fitness"),
    )
    add(
        "the top 1% of all designs by fitness, by number of wheels and limbs",
        figures.top_designs(data, fig_dir / "top1_wheels_limbs"),
    )
    for env in data.envs:
        for v in data.variants:
            add(
                f"{figures.label(v)}, {env}: the archive's descriptors pairwise, all replicates",
                figures.pairplot(data, env, v, fig_dir / f"pairplot_{env}_{v}"),
            )
    replayed: list[Replay] = []
    if replays:
        gl = render.gl_problem()
        for env in data.envs:
            paths = {}
            for v in data.variants:
                best = _best_run(data.group(env, v))
                if best is None:
                    continue
                try:  # the run's engine may not be installed here (MuJoCo Warp is optional)
                    backends.check_available(replay_config(best))
                except ConfigError as err:
                    skipped.append(
                        (f"replay of the best {figures.label(v)} design in {env}", str(err))
                    )
                    continue
                r = replay_best(best)
                replayed.append(r)
                paths[v] = r.trajectory
                if gl is None:
                    image = render.picture(r.morph, env, best.cfg)
                    png = render.save_png(image, fig_dir / f"robot_{env}_{v}.png")
                    made.append(
                        (
                            f"the best {figures.label(v)} design in {env} (chassis orange, "
                            "wheels red, limbs blue, sensors green, castors grey)",
                            png,
                        )
                    )
                else:
                    skipped.append((f"picture of the best {figures.label(v)} design in {env}", gl))
            if paths and gl is None and env == data.envs[0]:
                movie_of = max((r for r in replayed if r.env == env), key=lambda r: r.logged)
                run = next(x for x in data.runs if x.entry.name == movie_of.run)
                key = designlog.eval_key(run.cfg, movie_of.design)
                gif = render.movie(
                    movie_of.morph, env, key, run.cfg, fig_dir / f"robot_{env}_moving.gif"
                )
                made.append(
                    (
                        f"the best design in {env} ({movie_of.run}) moving: its first 10 "
                        "simulated seconds, replayed",
                        gif,
                    )
                )
            if paths:
                arena = data.runs[0].cfg.arena
                floor = top_view(env, arena)
                add(
                    f"{env}: trajectory heat maps of the best design of each variant",
                    figures.trajectories(paths, env, arena, floor, fig_dir / f"paths_{env}"),
                )
    else:
        skipped.append(("trajectories and pictures", "replays=False"))
    rows, comps = table(data)
    cl = claims(data)
    md = _markdown(data, rows, comps, cl, made, skipped, replayed, out)
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(_html(md, made, out))
    (out / "report.json").write_text(
        json.dumps(
            {
                "rows": [{**r, **{m: list(r[m]) for m in METRICS}} for r in rows],
                "claims": [dataclasses.asdict(c) for c in cl],
                "missing": data.missing,
                "skipped": skipped,
                "replays": [
                    {"run": r.run, "design": r.design, "logged": r.logged, "replayed": r.replayed}
                    for r in replayed
                ],
            },
            indent=1,
        )
    )
    return out / "report.html"


def _fmt(ms: tuple[float, float], metric: str) -> str:
    m, s = ms
    if math.isnan(m):
        return "–"
    return f"{m:.0f} \\| {s:.0f}" if metric == "coverage" else f"{m:.3f} \\| {s:.3f}"


def _markdown(
    data: StudyData,
    rows: list[dict[str, Any]],
    comps: list[dict[str, Any]],
    cl: list[Claim],
    made: list[tuple[str, Path]],
    skipped: list[tuple[str, str]],
    replayed: list[Replay],
    out: Path,
) -> str:
    study = data.study
    lines = [
        f"# Study report: {data.dir.name}",
        "",
        f"{len(study.runs)} runs: {', '.join(figures.label(v) for v in study.variants)} in "
        f"{', '.join(study.envs)}, seeds {', '.join(map(str, study.seeds))}; overrides "
        f"`{' '.join(study.overrides) or '(none)'}`.",
        "",
    ]
    if data.missing:
        lines += ["**Missing runs** (left out of every figure and number):", ""]
        lines += [f"- `{name}`: {why}" for name, why in data.missing] + [""]
    lines += [
        "## The table",
        "",
        "Mean \\| standard deviation over replicates (the paper's layout).",
        "",
        "| arena | variant | n | coverage | QD score | max fitness |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['env']} | {figures.label(r['variant'])} | {r['n']} | "
            + " | ".join(_fmt(r[m], m) for m in METRICS)
            + " |"
        )
    lines += [
        "",
        "Every pair of variants, two-sided Mann-Whitney U test and Cliff's delta "
        f"(`*` p < {stats.ALPHA}, `L` |δ| ≥ {stats.LARGE}):",
        "",
        "| arena | metric | A vs B | n | U | p | δ | |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in comps:
        x = c["cmp"]
        lines.append(
            f"| {c['env']} | {c['metric']} | {figures.label(c['a'])} vs "
            f"{figures.label(c['b'])} | {x.n_a}, {x.n_b} | {x.u:.1f} | {x.p:.3g} | "
            f"{x.delta:+.2f} | {x.markers()} |"
        )
    lines += [
        "",
        "## The paper's claims",
        "",
        "Decided from the data above (a claim that one variant beats another needs "
        f"p < {stats.ALPHA} and δ > 0 in every arena):",
        "",
    ]
    lines += [f"- **{c.verdict}** — {c.text}. {c.evidence}" for c in cl]
    lines += replay_lines(replayed)
    lines += ["", "## Figures", ""]
    for caption, png in made:
        lines += [f"![{caption}]({png.relative_to(out).as_posix()})", "", f"*{caption}*", ""]
    if skipped:
        lines += ["Skipped here:", ""] + [f"- {what}: {why}" for what, why in skipped] + [""]
    return "\n".join(lines) + "\n"


def _html(md: str, made: list[tuple[str, Path]], out: Path) -> str:
    """A self-contained page: the markdown's text, tables as tables, figures embedded."""
    body: list[str] = []
    table_rows: list[str] = []
    in_table = False

    def flush_table() -> None:
        if table_rows:
            cells = [r.strip("|").split(" | ") for r in table_rows if not set(r) <= set("|-")]
            head, *rest = cells
            body.append(
                "<table><tr>"
                + "".join(f"<th>{html.escape(c.strip())}</th>" for c in head)
                + "</tr>"
                + "".join(
                    "<tr>"
                    + "".join(f"<td>{html.escape(c.strip().replace(chr(92), ''))}</td>" for c in r)
                    + "</tr>"
                    for r in rest
                )
                + "</table>"
            )
            table_rows.clear()

    images = {png.relative_to(out).as_posix(): png for _, png in made}
    for line in md.splitlines():
        if line.startswith("|"):
            table_rows.append(line)
            in_table = True
            continue
        if in_table:
            flush_table()
            in_table = False
        if line.startswith("!["):
            src = line[line.index("](") + 2 : -1]
            data = base64.b64encode(images[src].read_bytes()).decode()
            mime = "image/gif" if src.endswith(".gif") else "image/png"
            body.append(
                f'<img src="data:{mime};base64,{data}" alt="{html.escape(src)}" '
                'style="max-width:100%">'
            )
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:])}</li>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush_table()
    style = (
        "body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}"
    )
    return (
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>sqevo report</title>"
        f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n"
    )
