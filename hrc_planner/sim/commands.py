"""`hrc-planner simulate`: one closed-loop run of a scenario."""

from __future__ import annotations

import json
from dataclasses import asdict
from enum import Enum
from pathlib import Path
from typing import Optional

import typer


class MeshcatMode(str, Enum):
    live = "live"
    html = "html"
    off = "off"


def simulate(
    scenario: Path = typer.Option(
        None, "--scenario", help="Scenario file (default: systems/shiitake_bench.yaml)."
    ),
    scenario_name: Optional[str] = typer.Option(
        None, "--scenario-name", help="Which scenario in the file (default: its first)."
    ),
    scenario_text: str = typer.Option(
        "{}", "--scenario-text", help="YAML layered over the scenario, e.g. '{planner: {d_safe: 0.15}}'."
    ),
    duration: Optional[float] = typer.Option(None, "--duration", help="Simulated seconds."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Seed of the mushroom placement, operator and noise."),
    out: Path = typer.Option(Path("runs/simulate"), "--out", help="Folder for the replay, config and metrics."),
    meshcat: MeshcatMode = typer.Option(
        MeshcatMode.html, "--meshcat", help="live: serve while running; html: save a replay; off."
    ),
    policy: Optional[str] = typer.Option(
        None, "--policy", help="Collaboration policy: manual, reactive, constant_velocity, astgcn or oracle."
    ),
    json_output: bool = typer.Option(False, "--json", help="Print the metrics as one JSON line last."),
) -> None:
    """Run the closed loop of a scenario and print its metrics."""
    from hrc_planner.sim.run import Simulate, WriteRunOutputs
    from hrc_planner.sim.scenario import ApplyPolicy, LoadScenario, ScenarioError, SeedScenario

    try:
        sc = LoadScenario(filename=scenario, scenario_name=scenario_name, scenario_text=scenario_text)
    except ScenarioError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2)
    if seed is not None:
        sc = SeedScenario(sc, seed)
    if policy is not None:
        try:
            sc = ApplyPolicy(sc, policy)
        except ScenarioError as e:
            typer.echo(f"error: {e}", err=True)
            raise typer.Exit(2)
    if duration is not None and duration < 0:
        typer.echo("error: --duration must be >= 0", err=True)
        raise typer.Exit(2)
    mc = None
    if meshcat != MeshcatMode.off:
        from pydrake.geometry import StartMeshcat

        mc = StartMeshcat()
        if meshcat == MeshcatMode.live:
            typer.echo(f"Meshcat: {mc.web_url()}", err=True)
    record = out / "replay.html" if meshcat == MeshcatMode.html else None
    metrics = Simulate(sc, duration=duration, meshcat=mc, record_html=record)
    WriteRunOutputs(out, sc, metrics)
    summary = asdict(metrics)
    if json_output:
        typer.echo(json.dumps(summary))
    else:
        lines = [
            f"simulated {metrics.duration_s:.1f} s in {metrics.wall_s:.1f} s (real-time factor {metrics.real_time_factor:.2f})",
            f"picked: robot {metrics.picked_robot}, operator {metrics.picked_operator}, dropped {metrics.dropped}",
            f"robot cycle time: {_fmt(metrics.cycle_time_s, 's')}",
            f"min robot-operator separation: {_fmt(metrics.min_separation_m, 'm', 3)}; contacts: {metrics.robot_operator_contacts}",
            f"peak contact force on a mushroom: {metrics.peak_force_n:.1f} N",
            f"replanning: p50 {_fmt(metrics.replan_ms_p50, 'ms')}, p99 {_fmt(metrics.replan_ms_p99, 'ms')} over {metrics.replans} ticks",
            f"replay: {metrics.replay or 'none'}; metrics: {out / 'metrics.json'}",
        ]
        typer.echo("\n".join(lines))


def _fmt(value, unit: str, digits: int = 2) -> str:
    return "n/a" if value is None else f"{value:.{digits}f} {unit}"


def register(app: typer.Typer) -> None:
    app.command("simulate")(simulate)
