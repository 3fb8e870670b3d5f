"""``python -m jaxlc.train ...``: the same as ``jaxlc train ...`` (jaxlc.cli.train)."""

import sys

from jaxlc import cli


def main(argv: list[str] | None = None) -> int:
    return cli.main(["train", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
