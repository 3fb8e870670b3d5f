"""``python -m jaxlc COMMAND ...``: the jaxlc command line (jaxlc.cli)."""

import sys

from jaxlc.cli import main

if __name__ == "__main__":
    sys.exit(main())
