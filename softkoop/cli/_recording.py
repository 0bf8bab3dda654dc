"""``softkoop recording export REC.sqlite``: fold the WAL in, so that the .sqlite file alone is complete."""
from __future__ import annotations

from ._common import EXIT_CONFIG, log

__all__ = ["add_parser", "main"]


def add_parser(sub) -> None:
    rec = sub.add_parser("recording", help="recording utilities")
    rsub = rec.add_subparsers(dest="action", required=True)
    ex = rsub.add_parser("export", help="checkpoint the WAL so that the .sqlite file alone is complete")
    ex.add_argument("recordings", nargs="+", help="recordings (.sqlite)")
    ex.add_argument("-o", "--dest", help="write a complete copy here instead (one recording only)")


def main(args) -> int:
    import sqlite3
    from pathlib import Path

    from ..hardware.config import ConfigError, check_output
    from ..hardware.recording import export_recording

    for path in args.recordings:
        try:
            if Path(path).exists() and not Path(path).is_file():
                raise ConfigError(f"recording: expected a recording file (.sqlite), received the folder or "
                                  f"device {str(path)!r}")
            if args.dest is not None:
                check_output("-o", args.dest, False, {f"recording {p}": p for p in args.recordings})
            out = export_recording(path, args.dest)
        except (FileNotFoundError, FileExistsError, ValueError, RuntimeError) as exc:
            log.error("%s", exc)
            return EXIT_CONFIG
        except (sqlite3.Error, OSError) as exc:
            log.error("recording: %r is not a readable recording (SQLite): %s", str(path), exc)
            return EXIT_CONFIG
        log.info("%s: complete on its own (WAL checkpointed)", out)
    return 0
