"""The ``farmroute`` console script (``main``) and ``python -m farmroute``."""

import sys


def main() -> None:
    """Run the command line (``farmroute.cli.run``). A Ctrl-C even while it starts up, before the
    command line is imported (half a second), ends as one line on stderr and exit code 130."""
    try:
        from farmroute.cli import run
    except KeyboardInterrupt:
        sys.stderr.write("interrupted; nothing written\n")
        sys.exit(130)
    run()


if __name__ == "__main__":  # pragma: no cover
    main()
