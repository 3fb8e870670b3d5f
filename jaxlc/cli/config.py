"""``jaxlc config``: print a resolved config as TOML, or list the built-in configs."""

from __future__ import annotations

import argparse

from jaxlc.cli.common import add_config_flags, config_from_args, print_config

HELP = "print the resolved config as TOML (or --list the built-in ones)"
DESCRIPTION = """Prints the config that --config and --set resolve to, every field with its comment
(jaxlc.config.dumps_toml); --config loads the output back to the same config."""
EXAMPLES = """examples:
  jaxlc config --config quick --set train.env_steps=20000 > my.toml   # then: jaxlc train --config my.toml
  jaxlc config --list
"""


def add_parser(sub) -> None:
    p = sub.add_parser("config", help=HELP, description=DESCRIPTION, epilog=EXAMPLES)
    add_config_flags(p)
    p.add_argument("--list", action="store_true", help="list the built-in configs (their names and files) and exit")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from jaxlc.config import builtin_configs, config_path

    if args.list:
        for name in builtin_configs():
            print(f"{name:10s} {config_path(name)}")
        return 0
    return print_config(config_from_args(args))
