"""`nao-lab recover`: re-write a trial log cut short by a crash as a valid, indexed MCAP file.

Keeps every complete message (those inside the chunk the file ends in too), the metadata
records and the attachments, and says what the cut cost; a complete log is re-written as it is.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from nao_lab.errors import ConfigError


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register `recover`."""
    parser = subparsers.add_parser(
        "recover",
        description=(
            "Re-write a trial log that a crash or power loss cut short (no summary, maybe a partial last chunk) "
            "as a valid MCAP file with its summary and indexes, which any MCAP reader opens: every complete "
            "message, those inside the cut chunk included, every metadata record and attachment. It prints "
            "what it recovered per topic and how many bytes the cut cost. A complete log is re-written as it is."
        ),
    )
    parser.add_argument("source", metavar="CRASHED.mcap", help="the log to recover")
    parser.add_argument("--output", metavar="FIXED.mcap", required=True, help="the file to write (never the input)")
    parser.add_argument("--force", action="store_true", help="overwrite --output if it exists")
    parser.add_argument("--json", action="store_true", help="print the counts as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Recover and print the counts; 0 on success."""
    from nao_lab.commands.common import print_json, print_table, writable_file
    from nao_lab.log.recover import DestinationExistsError, recover_log

    output = writable_file(args.output, "--output")
    try:
        report = recover_log(Path(args.source).expanduser(), output, overwrite=args.force)
    except DestinationExistsError:
        raise ConfigError("exists; pass --force to overwrite it", path=output) from None
    if args.json:
        print_json(report.as_dict())
        return 0
    rows = [
        ("input", f"{report.source} ({report.input_bytes} bytes)"),
        ("state", report.describe_input()),
        ("messages", f"{report.message_count} from {report.chunks} chunks"),
    ]
    rows += [(f"  {topic}", str(count)) for topic, count in sorted(report.messages_per_topic.items())]
    rows += [
        ("attachments", ", ".join(report.attachments) or "none"),
        ("metadata", ", ".join(report.metadata) or "none"),
        ("bytes", f"{report.kept_bytes} kept, {report.dropped_bytes} dropped"),
        ("output", f"{report.destination} ({report.output_bytes} bytes)"),
    ]
    if report.ids_renumbered:
        rows.append(("ids", "schema or channel ids renumbered (the input's were not 1, 2, 3, ...)"))
    rows += [("problem", problem) for problem in report.problems]
    print_table(rows, title="log recovery")
    return 0
