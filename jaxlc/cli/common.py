"""What the commands share: the parser class, the flags that mean the same everywhere,
and the error convention.

A command is a function of the parsed arguments that returns an exit status. A bad input
it raises (``user_errors()``: a ConfigError, RunError, ... or a CliError) becomes one line
``error: <message>`` on stderr and exit status 2; argparse's own usage errors look the same.
"""

from __future__ import annotations

import argparse
import os
import sys

from jaxlc.errors import NonFiniteError, RunError
from jaxlc.files import is_disk_full

# eval.split's scenario streams (jaxlc.evaluation.heldout.SPLITS; named here so --help imports no JAX).
SPLIT_NAMES = ("tuning", "validation", "test")


class CliError(ValueError):
    """A command line that cannot be run as given; the message names the flag."""


class Parser(argparse.ArgumentParser):
    """argparse's parser, with the epilog's examples kept as written and usage errors in one line."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"error: {message} (see {self.prog} --help)\n")


def user_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that mean a bad input (those of modules --help need not load are
    imported when one is raised: --help stays light)."""
    from jaxlc.analysis.tradeoff import TradeoffError
    from jaxlc.config import ConfigError
    from jaxlc.demos.format import DemoFormatError

    return (CliError, ConfigError, RunError, TradeoffError, DemoFormatError, OSError)


def fail(err: BaseException | str) -> int:
    print(f"error: {err}", file=sys.stderr)
    return 2


def stopped(err: BaseException, resume_command: str) -> int | None:
    """The exit status for a long command stopped by Ctrl-C (130) or a full disk (2), after
    saying how to continue (the last finished checkpoint is intact); None for other errors."""
    if isinstance(err, KeyboardInterrupt):
        print(f"\ninterrupted; continue from the last checkpoint with: {resume_command}", file=sys.stderr)
        return 130
    if isinstance(err, OSError) and is_disk_full(err):
        print(f"error: {err}; free some space there, then continue with: {resume_command}", file=sys.stderr)
        return 2
    return None


def run(command, args: argparse.Namespace) -> int:
    """``command(args)``, with a bad input reported as one line and exit status 2 (a loss
    that became NaN or Inf, not a bad input: exit status 3)."""
    try:
        return command(args)
    except user_errors() as err:  # the except clauses are evaluated only when something was raised
        return fail(err)
    except NonFiniteError as err:
        fail(err)
        return 3
    except KeyboardInterrupt:
        print("\ninterrupted", file=sys.stderr)
        return 130


# --- flags -----------------------------------------------------------------------------------
def add_set_flag(p: argparse.ArgumentParser, what: str = "config value", example: str = "train.env_steps=4000") -> None:
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help=f"override one {what} (repeatable), e.g. --set {example}",
    )


def add_config_flags(p: argparse.ArgumentParser, example: str = "train.env_steps=4000") -> None:
    """--config NAME|FILE and --set SECTION.KEY=VALUE: every command that reads a config."""
    from jaxlc.config import builtin_configs

    p.add_argument(
        "--config",
        default=None,
        metavar="NAME|FILE",
        help=f"a built-in config ({', '.join(builtin_configs())}) or a TOML file (default: default)",
    )
    add_set_flag(p, example=example)


def add_out_flag(p: argparse.ArgumentParser, what: str, default: str | None = None, default_text: str = "") -> None:
    """--out DIR: always a directory, on every command that writes."""
    p.add_argument(
        "--out", default=default, metavar="DIR", help=f"directory for {what} (default: {default_text or default})"
    )


def add_episodes_flag(p: argparse.ArgumentParser, help: str) -> None:
    p.add_argument("--episodes", type=int, default=None, metavar="N", help=help)


def add_ensemble_flag(p: argparse.ArgumentParser) -> None:
    """--ensemble RULES|none: each method's seed networks deciding together, as eval.ensembles."""
    p.add_argument(
        "--ensemble",
        default=None,
        metavar="RULES|none",
        help="comma-separated rules (mean, unanimous) of each method's seeds deciding together, or none "
        "(default: the run's eval.ensembles)",
    )


def ensemble_rules(text: str | None) -> list[str] | None:
    """--ensemble's value: None (the run's eval.ensembles), [] for "none", else the rules."""
    return None if text is None else [] if text.strip() == "none" else comma_list(text)


def add_print_config_flag(p: argparse.ArgumentParser, what: str = "the resolved config") -> None:
    p.add_argument("--print-config", action="store_true", help=f"print {what} as TOML and exit (nothing runs)")


def comma_list(text: str | None) -> list[str] | None:
    """'a, b,' -> ['a', 'b']; None stays None (the flag was not given)."""
    return None if text is None else [item.strip() for item in text.split(",") if item.strip()]


def numbers(kind, flag: str):
    """An argparse type: comma-separated numbers of ``kind`` (a usage error names ``flag``)."""

    def parse(text: str) -> list:
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} {text!r}: expected comma-separated numbers") from None

    return parse


# --- configs and run directories ---------------------------------------------------------------
def config_from_args(args: argparse.Namespace, extra: list[str] = ()):
    """The config that --config and --set (then ``extra`` overrides) resolve to."""
    from jaxlc.config import load_config

    return load_config(args.config, [*args.overrides, *extra])


def saved_config(run_dir: str, flag: str):
    """The config a run directory holds (its config.toml)."""
    from jaxlc.config import load_config
    from jaxlc.harness.rundir import CONFIG_FILE

    path = os.path.join(run_dir, CONFIG_FILE)
    if not os.path.exists(path):
        raise CliError(f"{flag} {run_dir}: no {CONFIG_FILE} there, so it is not a jaxlc run directory")
    return load_config(path, saved=True)


def print_config(cfg) -> int:
    from jaxlc.config import dumps_toml

    print(dumps_toml(cfg), end="")
    return 0


def fresh_run_dir(base: str) -> str:
    """``base``, or ``base-2``, ``base-3``... : the first that is new or empty (for runs
    without --out, so the main command can be run again; an explicit --out never is)."""
    candidate, n = base, 1
    while os.path.exists(candidate) and not (os.path.isdir(candidate) and not os.listdir(candidate)):
        n += 1
        candidate = f"{base}-{n}"
    return candidate
