"""The one CLI: ``python -m pipeline.stage NAME [options]``, ``--list``, ``--verify PATH``.

It only parses, looks the stage up and runs it; errors print one line and exit non-zero
(2 for usage and parameter errors, 1 for bad input data or artifacts).
"""

from __future__ import annotations

import sys

from pipeline import cli

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = cli.build_parser()
    args = parser.parse_args(argv)
    return cli.run(args, parser)


if __name__ == "__main__":
    sys.exit(main())
