"""The study's report: per policy (and variation), the mean and 95 % confidence interval of each
measure over seeds, as a markdown table and matplotlib bar charts; and the paired difference of
every policy against `reactive`, paired by seed.

Paired statistics (`PairedStatistics`): for a metric, a policy and a variation, the pairs are
the seeds on which both the policy's run and reactive's run (same variation) give a finite
value; d_i = policy_i - reactive_i.
- `diff`: the mean paired difference, mean(d).
- `ci95`: [low, high], the two-sided 95 % Student-t interval of that mean,
  mean(d) -/+ t(0.975, n-1) sd(d) / sqrt(n) (None for n < 2).
- `p`: the two-sided Wilcoxon signed-rank p-value of d (scipy.stats.wilcoxon with its defaults:
  zero differences dropped, method "auto": the exact distribution for small samples, else the
  normal approximation); 1.0 when every difference is zero; None without a pair, or with one
  pair that differs.
- `p_t`: the two-sided paired t-test p-value (None for n < 2 or zero spread: all equal);
  `n`: the number of pairs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import numpy as np
from scipy import stats

from hrc_planner.study.sweep import SweepStore, VariationLabel

# (run metric, column title, format) of the report's table, in order.
REPORT_METRICS: tuple[tuple[str, str, str], ...] = (
    ("throughput_per_min", "throughput [1/min]", "{:.2f}"),
    ("mushroom_cycle_time_s", "cycle time [s]", "{:.2f}"),
    ("interaction_delay_s", "interaction delay [s]", "{:.2f}"),
    ("robot_idle_s", "robot idle [s]", "{:.1f}"),
    ("min_separation_m", "min separation [m]", "{:.3f}"),
    ("safety_stops", "safety stops", "{:.1f}"),
    ("damage_rate", "damage rate", "{:.2f}"),
    ("drop_rate", "drop rate", "{:.2f}"),
    ("picked_robot", "robot picks", "{:.1f}"),
    ("picked_operator", "operator picks", "{:.1f}"),
    ("robot_operator_contacts", "contacts", "{:.2f}"),
)
BASELINE_POLICY = "reactive"
# Metrics of the paired comparison: the table's, the robot's own cycle, the response measures
# (hrc_planner/sim/delays.py) and those of the shared-shelf collaboration.
PAIRED_METRICS: tuple[str, ...] = tuple(m for m, _, _ in REPORT_METRICS) + (
    "cycle_time_s", "single_cycle_s", "response_rate",
    "conflicts", "robot_retreats", "operator_hesitation_s", "co_picks", "handovers",
)  # fmt: skip


def MeanCI(values: Sequence, confidence: float = 0.95) -> tuple[Optional[float], Optional[float], int]:
    """(mean, half-width of the two-sided Student-t confidence interval, n) of the finite values
    (half-width None for n < 2; mean None for n = 0)."""
    v = np.array([float(x) for x in values if x is not None and np.isfinite(float(x))])
    n = len(v)
    if n == 0:
        return None, None, 0
    if n == 1:
        return float(v[0]), None, 1
    half = stats.t.ppf(0.5 + confidence / 2, n - 1) * v.std(ddof=1) / np.sqrt(n)
    return float(v.mean()), float(half), n


# Spec fields that a sweep folder binds (study.sweep.SweepBinding); a folder written before the
# binding existed may mix them, and its runs are then grouped apart by them too.
_SETUP_FIELDS = ("duration", "scenario_file", "scenario_name", "scenario_text")


def _GroupedRecords(records: Sequence[dict]) -> dict[tuple[str, str], list[dict]]:
    """Records per (policy, variation), as `GroupRecords`."""
    differing = [f for f in _SETUP_FIELDS if len({repr(r["spec"].get(f)) for r in records}) > 1]
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in records:
        spec = r["spec"]
        setup = [(f, spec.get(f)) for f in differing]
        variation = VariationLabel(setup + [tuple(kv) for kv in spec.get("vary", ())])
        groups.setdefault((spec["policy"], variation), []).append(r)
    return groups


def GroupRecords(records: Sequence[dict]) -> dict[tuple[str, str], list[dict]]:
    """Metrics per (policy, variation), in first-seen order. Runs never share a group unless
    they share the variation and the setup (duration, scenario): where the records differ in
    a setup field, it is part of the variation label."""
    return {k: [r["metrics"] for r in rs] for k, rs in _GroupedRecords(records).items()}


def _Value(record: dict, metric: str) -> Optional[float]:
    """The record's metric as a float, None where it is missing, null or not finite.

    Raises:
        ValueError naming the run when the value is not a number.
    """
    v = record["metrics"].get(metric)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"run {record.get('run_id', '?')}: {metric} is not a number ({v!r})")
    return float(v) if np.isfinite(v) else None


def PairedDifference(a: Sequence[float], b: Sequence[float], confidence: float = 0.95) -> dict:
    """Paired statistics of a - b (module docstring): {"diff", "ci95", "p", "p_t", "n"}.

    Raises:
        ValueError when a and b differ in length or hold a non-finite value.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired samples must be two equal-length lists, got {a.shape} and {b.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("paired samples must be finite")
    d = a - b
    n = len(d)
    if n == 0:
        return {"diff": None, "ci95": None, "p": None, "p_t": None, "n": 0}
    mean = float(d.mean())
    if n < 2:
        return {"diff": mean, "ci95": None, "p": 1.0 if mean == 0 else None, "p_t": None, "n": 1}
    sd = float(d.std(ddof=1))
    half = float(stats.t.ppf(0.5 + confidence / 2, n - 1) * sd / np.sqrt(n))
    if not np.any(d != 0):
        p = 1.0
    else:
        p = float(stats.wilcoxon(d, zero_method="wilcox", alternative="two-sided").pvalue)
    p_t = float(stats.ttest_1samp(d, 0.0).pvalue) if sd > 0 else None
    return {"diff": mean, "ci95": [mean - half, mean + half], "p": p, "p_t": p_t, "n": n}


def PairedStatistics(records: Sequence[dict], metrics: Sequence[str] = PAIRED_METRICS,
                     baseline: str = BASELINE_POLICY) -> dict:  # fmt: skip
    """{metric: {policy (or "policy|variation"): PairedDifference against `baseline`}}, paired
    by seed within each variation, for each of `metrics` that some run records (non-null); {}
    when no run of `baseline` is there.

    Raises:
        ValueError when a group holds two runs of one seed, or a metric is not a number.
    """
    from hrc_planner.sim.scenario import POLICIES

    groups = _GroupedRecords(records)
    by_seed = {}
    for key, rs in groups.items():
        seeds = [r["spec"]["seed"] for r in rs]
        if len(set(seeds)) != len(seeds):
            dup = sorted({s for s in seeds if seeds.count(s) > 1})
            raise ValueError(f"{key[0]}{'|' + key[1] if key[1] else ''}: more than one run of seed(s) {dup}")
        by_seed[key] = {r["spec"]["seed"]: r for r in rs}
    order = sorted(groups, key=lambda k: (POLICIES.index(k[0]) if k[0] in POLICIES else 99, k[1]))
    out: dict = {}
    for metric in metrics:
        if all(_Value(r, metric) is None for r in records):
            continue
        entry = {}
        for policy, variation in order:
            base = by_seed.get((baseline, variation))
            if policy == baseline or base is None:
                continue
            a, b = [], []
            for seed, r in by_seed[(policy, variation)].items():
                if seed in base:
                    x, y = _Value(r, metric), _Value(base[seed], metric)
                    if x is not None and y is not None:
                        a.append(x)
                        b.append(y)
            entry[f"{policy}|{variation}" if variation else policy] = PairedDifference(a, b)
        if entry:
            out[metric] = entry
    return out


def PairedTable(paired: dict, baseline: str = BASELINE_POLICY) -> str:
    """Markdown: one row per metric, one column per policy: diff [95 % CI] (p, n)."""
    if not paired:
        return f"No `{baseline}` runs to pair with.\n"
    policies: list[str] = []
    for entry in paired.values():
        policies += [p for p in entry if p not in policies]
    lines = ["| metric | " + " | ".join(policies) + " |", "|" + "---|" * (len(policies) + 1)]
    for metric, entry in paired.items():
        cells = []
        for p in policies:
            e = entry.get(p)
            if e is None or e["diff"] is None:
                cells.append("n/a")
                continue
            ci = f" [{e['ci95'][0]:.3g}, {e['ci95'][1]:.3g}]" if e["ci95"] else ""
            pv = f"p={e['p']:.3g}" if e["p"] is not None else "p n/a"
            cells.append(f"{e['diff']:+.3g}{ci} ({pv}, n={e['n']})")
        lines.append(f"| {metric} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def ReportTable(records: Sequence[dict]) -> tuple[str, dict]:
    """(markdown table, {"policy|variation": {metric: {"mean", "ci95", "n"}}})."""
    from hrc_planner.sim.scenario import POLICIES

    groups = GroupRecords(records)
    order = sorted(groups, key=lambda k: (POLICIES.index(k[0]) if k[0] in POLICIES else 99, k[1]))
    varies = any(v for _, v in order)
    head = ["policy"] + (["variation"] if varies else []) + ["runs"] + [t for _, t, _ in REPORT_METRICS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    summary: dict = {}
    for key in order:
        ms = groups[key]
        cells = [key[0]] + ([key[1] or "-"] if varies else []) + [str(len(ms))]
        entry = {}
        for metric, _, fmt in REPORT_METRICS:
            mean, half, n = MeanCI([m.get(metric) for m in ms])
            entry[metric] = {"mean": mean, "ci95": half, "n": n}
            if mean is None:
                cells.append("n/a")
            elif half is None:
                cells.append(fmt.format(mean))
            else:
                cells.append(f"{fmt.format(mean)} ± {fmt.format(half)}")
        summary[f"{key[0]}|{key[1]}" if key[1] else key[0]] = entry
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n", summary


def _PairedPlot(plt, metric: str, entry: dict, plots_dir: Path) -> Optional[Path]:
    """`plots/paired_<metric>.png`: each policy's mean paired difference with its 95 % interval."""
    rows = [(p, e) for p, e in entry.items() if e["diff"] is not None]
    if not rows:
        return None
    title = next((t for m, t, _ in REPORT_METRICS if m == metric), metric)
    fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(rows)), 3.2))
    diffs = [e["diff"] for _, e in rows]
    err = np.array([[e["diff"] - e["ci95"][0], e["ci95"][1] - e["diff"]] if e["ci95"] else [0.0, 0.0] for _, e in rows]).T
    ax.bar(range(len(rows)), diffs, yerr=err, capsize=4, color="#dd8452")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(range(len(rows)), [f"{p}\np={e['p']:.2g}" if e["p"] is not None else p for p, e in rows],
                  rotation=30, ha="right")  # fmt: skip
    ax.set_ylabel(f"{title} - {BASELINE_POLICY}")
    ax.set_title(f"{title}: paired by seed against {BASELINE_POLICY} (mean, 95 % CI)", fontsize=9)
    fig.tight_layout()
    path = plots_dir / f"paired_{metric}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def WriteReport(out: str | Path) -> dict:
    """Writes `<out>/report.md` and `<out>/plots/<metric>.png` from the sweep's run records.

    Returns:
        {"runs": N, "report": path, "plots": [paths], "groups": {...}, "paired": {...}} (the
        groups as in `ReportTable`, the paired statistics as in `PairedStatistics`).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    store = SweepStore(out)
    records = store.Records()
    if not records:
        raise ValueError(f"no run records under {store.runs_dir}")
    table, summary = ReportTable(records)
    paired = PairedStatistics(records)
    seeds = sorted({r["spec"]["seed"] for r in records})
    durations = sorted({r["spec"]["duration"] for r in records})
    text = (
        f"# Collaboration study\n\n{len(records)} runs, seeds {seeds[0]}-{seeds[-1]} ({len(seeds)}), "
        f"{', '.join(f'{d:g}' for d in durations)} s simulated each. Means over seeds ± the half-width "
        "of the 95 % Student-t confidence interval. Definitions: docs/metrics.md.\n\n" + table
        + f"\n## Paired by seed, against {BASELINE_POLICY}\n\nMean paired difference (policy - "
        f"{BASELINE_POLICY}) [95 % Student-t interval] (two-sided Wilcoxon signed-rank p, pairs).\n\n"
        + PairedTable(paired)
    )
    report = store.out / "report.md"
    report.write_text(text)
    plots_dir = store.out / "plots"
    plots_dir.mkdir(exist_ok=True)
    plots = []
    labels = list(summary)
    for metric, title, _ in REPORT_METRICS:
        means = [summary[k][metric]["mean"] for k in labels]
        if all(m is None for m in means):
            continue
        halves = [summary[k][metric]["ci95"] or 0.0 for k in labels]
        fig, ax = plt.subplots(figsize=(max(4.0, 1.1 * len(labels)), 3.2))
        ax.bar(range(len(labels)), [m if m is not None else np.nan for m in means], yerr=halves, capsize=4,
               color="#4c72b0")  # fmt: skip
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right")
        ax.set_ylabel(title)
        ax.set_title(f"{title} (mean, 95 % CI)")
        fig.tight_layout()
        path = plots_dir / f"{metric}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        plots.append(str(path))
    for metric, entry in paired.items():
        path = _PairedPlot(plt, metric, entry, plots_dir)
        if path is not None:
            plots.append(str(path))
    return {"runs": len(records), "report": str(report), "plots": plots, "groups": summary, "paired": paired}
