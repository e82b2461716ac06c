"""The one CLI: ``python -m pipeline.stage NAME [options]``, ``--list``, ``--verify PATH``.

It only parses, looks the stage up and runs it; errors print one line and exit non-zero
(2 for usage and parameter errors, 1 for bad input data or artifacts).

Run as a program it ends with ``os._exit`` once its exit handlers ran and its streams are
flushed: every file it writes is closed (and published) before :func:`main` returns, and the
interpreter's teardown of torch, MuJoCo and the rest costs 1-2.5 s per stage run for nothing.
"""

from __future__ import annotations

import atexit
import os
import sys

from pipeline import cli

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = cli.build_parser()
    args = parser.parse_args(argv)
    return cli.run(args, parser)


def _exit_now(code: list[int]) -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code[0])


if __name__ == "__main__":
    _code = [1]  # an uncaught exception (its traceback printed first) exits 1, as usual
    atexit.register(_exit_now, _code)  # first registered: runs after every other exit handler
    try:
        _code[0] = main()
    except SystemExit as exc:  # argparse's usage errors (2), sys.exit elsewhere
        _code[0] = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        raise
    except KeyboardInterrupt:
        _code[0] = 130
        raise
    sys.exit(_code[0])
