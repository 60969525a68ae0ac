"""`hrc-planner simulate`: one closed-loop run of a scenario.

The flags and the scenario are checked before anything runs; the run folder then holds the
configuration as run (`scenario.yaml`, written at the start) and, at the end, `metrics.json`
(and `replay.html`). SIGINT or SIGTERM stops the run between steps: the metrics of the time
reached are written, marked `"complete": false`, and the command exits with code 130.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from hrc_planner.errors import CommandErrors, InputError, JsonText

INTERRUPTED_EXIT_CODE = 130
MAX_SEED = 2**31 - 2  # the operator's seed is seed + 1, and Drake's seeds are 32-bit


class MeshcatMode(str, Enum):
    live = "live"
    html = "html"
    off = "off"


def CheckDuration(duration: Optional[float], flag: str = "--duration") -> None:
    if duration is not None and not (math.isfinite(duration) and duration >= 0):
        raise InputError(f"{flag}: must be a finite number >= 0, got {duration}")


def CheckSeed(seed: Optional[int], flag: str = "--seed") -> None:
    if seed is not None and not 0 <= seed <= MAX_SEED:
        raise InputError(f"{flag}: must be in [0, {MAX_SEED}], got {seed}")


def StartLocalMeshcat(host: str = "localhost"):
    """A Meshcat server listening on `host` only ("localhost" by default; "*" for every
    interface)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    if not host:
        raise InputError("--meshcat-host: must not be empty (use '*' for every interface)")
    try:
        return Meshcat(MeshcatParams(host=host))
    except RuntimeError as e:
        raise InputError(f"--meshcat-host {host}: cannot start Meshcat there ({e})") from None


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
    out: Path = typer.Option(
        Path("runs/simulate"), "--out", help="Folder for the replay, config and metrics (an older run there is replaced)."
    ),
    meshcat: MeshcatMode = typer.Option(
        MeshcatMode.html, "--meshcat", help="live: serve while running; html: save a replay; off."
    ),
    meshcat_host: str = typer.Option(
        "localhost", "--meshcat-host", help="Interface Meshcat listens on; '*' opens it to the network."
    ),
    policy: Optional[str] = typer.Option(
        None, "--policy", help="Collaboration policy: manual, reactive, constant_velocity, astgcn or oracle."
    ),
    json_output: bool = typer.Option(False, "--json", help="Print the metrics as one JSON line last."),
) -> None:
    """Run the closed loop of a scenario and print its metrics."""
    from hrc_planner.sim.run import Simulate
    from hrc_planner.sim.run_folder import PrepareRunFolder, StopOnSignals, WriteMetrics
    from hrc_planner.sim.scenario import ApplyPolicy, CheckMushroomPlacement, LoadScenario, SeedScenario

    CheckDuration(duration)
    CheckSeed(seed)
    sc = LoadScenario(filename=scenario, scenario_name=scenario_name, scenario_text=scenario_text)
    if seed is not None:
        sc = SeedScenario(sc, seed)
        CheckMushroomPlacement(sc)
    if policy is not None:
        sc = ApplyPolicy(sc, policy)
    if duration is not None:
        sc.simulation_duration = float(duration)  # scenario.yaml records the run as run
    # From here on, a signal stops the run and its metrics are still written (the loop
    # ends at once when the signal came before it started).
    with StopOnSignals() as stop:
        mc = None
        if meshcat != MeshcatMode.off:
            mc = StartLocalMeshcat(meshcat_host)
        PrepareRunFolder(out, sc)
        if mc is not None and meshcat == MeshcatMode.live:
            typer.echo(f"Meshcat: {mc.web_url()}", err=True)
        record = out / "replay.html" if meshcat == MeshcatMode.html else None
        metrics = Simulate(sc, duration=sc.simulation_duration, meshcat=mc, record_html=record, stop=stop)
    summary = asdict(metrics)
    WriteMetrics(out, summary)
    if json_output:
        typer.echo(JsonText(summary))
    else:
        lines = [
            f"simulated {metrics.duration_s:.1f} s in {metrics.wall_s:.1f} s (real-time factor {metrics.real_time_factor:.2f})",
            f"picked: robot {metrics.picked_robot}, operator {metrics.picked_operator}, dropped {metrics.dropped}",
            f"robot cycle time: {_fmt(metrics.cycle_time_s, 's')}",
            f"min robot-operator separation: {_fmt(metrics.min_separation_m, 'm', 3)}; contacts: {metrics.robot_operator_contacts}",
            f"peak contact force on a mushroom: {metrics.peak_force_n:.1f} N",
            f"replanning: p50 {_fmt(metrics.replan_ms_p50, 'ms')}, p99 {_fmt(metrics.replan_ms_p99, 'ms')} over {metrics.replans} ticks",
            f"replay: {_Replay(metrics)}; metrics: {out / 'metrics.json'}",
        ]
        typer.echo("\n".join(lines))
    if stop.requested:
        typer.echo(
            f"interrupted at {metrics.duration_s:.2f} s of {sc.simulation_duration:g} s; "
            f"partial metrics in {out / 'metrics.json'} (complete: {str(metrics.complete).lower()})",
            err=True,
        )
        raise typer.Exit(INTERRUPTED_EXIT_CODE)


def _Replay(metrics) -> str:
    if metrics.replay is None:
        return "none"
    return f"{metrics.replay} ({metrics.replay_bytes / 1e6:.1f} MB)"


def _fmt(value, unit: str, digits: int = 2) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.{digits}f} {unit}"


def register(app: typer.Typer) -> None:
    app.command("simulate")(CommandErrors(simulate))
