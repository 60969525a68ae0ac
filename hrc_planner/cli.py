"""The `hrc-planner` command.

Each stage registers its own subcommands from a small `commands` module that imports its
heavy dependencies (torch, pydrake) only inside the command functions, so `hrc-planner --help`
stays fast.
"""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="hrc-planner",
    help="Human-robot collaborative shiitake picking: simulate, train, evaluate, tune, sweep.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Modules with a `register(app: typer.Typer) -> None` function.
_COMMAND_MODULES = (
    "hrc_planner.sim.commands",
    "hrc_planner.motion.commands",
    "hrc_planner.grasp.commands",
    "hrc_planner.tuning.commands",
    "hrc_planner.study.commands",
)

for _name in _COMMAND_MODULES:
    importlib.import_module(_name).register(app)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
