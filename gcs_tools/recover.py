"""log-recover: rewrite a truncated recording as a finished, indexed MCAP file.

    log-recover logs/sitl-20250101-120000-i0.mcap.part          # -> logs/sitl-20250101-120000-i0.mcap
    log-recover logs/sitl-20250101-120000-i0.mcap.part -o saved.mcap

A recording whose ``sitl-run`` was killed (``kill -9``, out of memory, power loss) stays a
``NAME.mcap.part`` without index or footer: our own tools read it linearly, but Foxglove and
other MCAP readers want a finished file. This copies every readable record (schemas, channels,
messages of every complete chunk, metadata, attachments) into ``OUT`` (default: the name without
``.part``, or ``NAME.recovered.mcap``) and finishes it (`sitl.recorder.reader.recover`). An existing
output is never overwritten. Exit status 0: the source was complete; 3: the source was
truncated and what survived was saved; 1/2: nothing could be saved / bad arguments.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sitl.recorder.reader import LogFileError, recover


def default_output(src: Path) -> Path:
    if src.name.endswith(".mcap.part"):
        out = src.with_name(src.name[:-len(".part")])
        if not out.exists():
            return out
    stem = src.name.split(".mcap")[0]
    return src.with_name(f"{stem}.recovered.mcap")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="log-recover", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", help="the truncated recording (usually NAME.mcap.part)")
    ap.add_argument("-o", "--output", metavar="OUT", help="output file (must not exist)")
    args = ap.parse_args(argv)
    src = Path(args.recording)
    out = Path(args.output) if args.output else default_output(src)
    if out.exists():
        print(f"log-recover: {out} exists; not overwriting (give -o OUT)", file=sys.stderr)
        return 2
    try:
        result = recover(src, out)
    except (OSError, LogFileError) as e:          # unreadable, not MCAP, cannot write OUT
        print(f"log-recover: {e}", file=sys.stderr)
        return 1
    except ValueError as e:                        # OUT is the source itself
        print(f"log-recover: {e}", file=sys.stderr)
        return 2
    state = f"truncated ({result.stop_reason})" if result.truncated else "complete"
    print(f"{out}: {result.messages} messages, {result.channels} channels, {result.metadata} metadata "
          f"records recovered; source was {state}")
    if result.messages == 0:
        return 1
    return 3 if result.truncated else 0


if __name__ == "__main__":
    sys.exit(main())
