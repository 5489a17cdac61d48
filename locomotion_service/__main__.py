"""`python -m locomotion_service [--host H] [--port P] [--data-dir D]`: the same as `locomotion serve`."""
from __future__ import annotations

import argparse

from .server import serve


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m locomotion_service",
                                     description="start the locomotion REST service")
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument("--data-dir", default=None, help="default: $LOCOMOTION_DATA_DIR or ./var")
    args = parser.parse_args(argv)
    serve(args.host, args.port, args.data_dir)


if __name__ == "__main__":
    main()
