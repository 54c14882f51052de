"""`rtlctl` and `python -m rtlctl`.

The CLI is imported inside `run()` so that a Ctrl-C while it is still loading (a slow machine
takes a second or more) is the same one line and exit 130 as a Ctrl-C later, never a traceback.
"""

from __future__ import annotations

import sys


def run() -> None:
    try:
        from rtlctl.cli import main
    except KeyboardInterrupt:
        sys.stderr.write("rtlctl: interrupted (Ctrl-C).\n")
        sys.exit(130)
    main()


if __name__ == "__main__":
    run()
