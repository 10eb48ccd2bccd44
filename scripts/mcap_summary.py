#!/usr/bin/env python3
"""An independent reader of a glance recording: the Python `mcap` package
(installed into .xtask/py by `cargo xtask setup`) opens FILE.mcap and prints
one JSON object: every channel with its schema and message count, in the
order the messages were written, and whether the log times never go back.

    .xtask/py/bin/python3 scripts/mcap_summary.py FILE.mcap
"""
import json
import sys

from mcap.reader import make_reader


def main(path):
    channels = {}
    last = None
    ordered = True
    messages = 0
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            c = channels.setdefault(
                channel.topic,
                {
                    "topic": channel.topic,
                    "message_encoding": channel.message_encoding,
                    "schema_name": schema.name if schema else None,
                    "schema_encoding": schema.encoding if schema else None,
                    "count": 0,
                },
            )
            c["count"] += 1
            messages += 1
            if last is not None and message.log_time < last:
                ordered = False
            last = message.log_time
        summary = reader.get_summary()
    print(
        json.dumps(
            {
                "messages": messages,
                "time_ordered": ordered,
                "summary_message_count": summary.statistics.message_count
                if summary and summary.statistics
                else None,
                "channels": sorted(channels.values(), key=lambda c: c["topic"]),
                "summary_channels": sorted(c.topic for c in summary.channels.values())
                if summary
                else [],
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
