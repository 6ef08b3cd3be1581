"""Reads a mission file with Foxglove's Python MCAP reader (the `mcap` package on PyPI),
another implementation than the Rust crate the station writes with, and checks every
message against its channel's schema.

    check_mcap.py FILE.mcap

Reads the file twice: in order, checking every chunk's and the data section's CRC, and
through its summary (the index the station writes on close). Every message must be JSON
that fits its channel's JSON Schema (2020-12). Prints one JSON object on stdout:
{"topics": {topic: messages}, "statistics": {topic: messages} or null without a summary,
"schemas": {topic: schema name}, "errors": [...]}; exits 1 if there are errors.
"""

import json
import sys

from jsonschema import Draft202012Validator
from mcap.reader import make_reader


def main(path):
    errors = []
    topics = {}
    schemas = {}
    validators = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            topics[topic] = topics.get(topic, 0) + 1
            if channel.id not in validators:
                schemas[topic] = schema.name if schema else None
                if schema is None or schema.encoding != "jsonschema":
                    errors.append(f"{topic}: schema {schema and schema.encoding}")
                    validators[channel.id] = None
                else:
                    validators[channel.id] = Draft202012Validator(json.loads(schema.data))
            if channel.message_encoding != "json":
                errors.append(f"{topic}: message encoding {channel.message_encoding}")
                continue
            validator = validators[channel.id]
            try:
                value = json.loads(message.data)
            except ValueError as e:
                errors.append(f"{topic}: a message is not JSON: {e}")
                continue
            if validator is not None:
                for error in validator.iter_errors(value):
                    if len(errors) < 20:
                        errors.append(f"{topic}: {error.message} at {list(error.path)}")
    with open(path, "rb") as stream:
        summary = make_reader(stream).get_summary()
    statistics = None
    if summary is not None and summary.statistics is not None:
        statistics = {
            summary.channels[channel_id].topic: count
            for channel_id, count in summary.statistics.channel_message_counts.items()
        }
    print(json.dumps({"topics": topics, "statistics": statistics, "schemas": schemas, "errors": errors}))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
