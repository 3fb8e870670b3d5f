"""The jaxlc command line: ``jaxlc COMMAND ...`` (the same as ``python -m jaxlc COMMAND ...``).

One module per command (group); the flags mean the same on every command: ``--config
NAME|FILE`` and repeatable ``--set SECTION.KEY=VALUE`` wherever a config is read, ``--seeds N``
a count of training seeds, ``--eval-seed`` held-out scenario seed(s), ``--scenario-seed`` the
first scenario of a generated, recorded or viewed episode, ``--episodes N`` episodes, and
``--out DIR`` always a directory. A bad input exits with status 2 and one line
``error: ...`` on stderr (jaxlc.cli.common). Every command caches the programs it compiles
(jaxlc.compile_cache), so a second run of a config starts sooner.
"""

from __future__ import annotations

from jaxlc import __version__, compile_cache
from jaxlc.cli import ablate, analyse, common, config, demos, evaluate, train, viz

COMMANDS = (train, evaluate, ablate, analyse, demos, viz, config)


def build_parser() -> common.Parser:
    p = common.Parser(
        prog="jaxlc",
        description="jaxlc: lane-change decisions with demonstration-aided D3QN, in JAX.",
        epilog="`jaxlc COMMAND --help` shows a command's flags and examples.",
    )
    p.add_argument("--version", action="version", version=f"jaxlc {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        command.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    compile_cache.enable()  # before the command compiles anything
    return common.run(args.func, args)
