"""Reads an openvln recording with the `mcap` package and validates every JSON message against
the JSON Schema of its channel. Prints {"messages": N, "by_topic": {...}, "invalid": [...],
"schemas": [...]} as JSON; exits 1 if a message is invalid or undecodable.

A recording cut off by a crash has no summary: it is read linearly (NonSeekingReader) up to its
last complete chunk, with `--truncated-ok`.
"""

import json
import sys
from collections import Counter

import jsonschema
from mcap.reader import NonSeekingReader


def main() -> int:
    path = sys.argv[1]
    truncated_ok = "--truncated-ok" in sys.argv[2:]
    by_topic: Counter = Counter()
    invalid = []
    validators = {}
    schemas = set()
    truncated = None
    with open(path, "rb") as f:
        reader = NonSeekingReader(f, validate_crcs=True)
        try:
            # In file order: ordering by log time would read the whole stream first.
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                by_topic[channel.topic] += 1
                if channel.message_encoding != "json":
                    continue
                try:
                    obj = json.loads(message.data)
                except ValueError as e:
                    invalid.append(f"{channel.topic}: not JSON: {e}")
                    continue
                if schema is None or schema.id == 0:
                    continue
                if schema.encoding != "jsonschema":
                    invalid.append(f"{channel.topic}: schema encoding {schema.encoding}")
                    continue
                if schema.id not in validators:
                    doc = json.loads(schema.data)
                    cls = jsonschema.validators.validator_for(doc)
                    cls.check_schema(doc)
                    validators[schema.id] = cls(doc)
                    schemas.add(schema.name)
                for err in validators[schema.id].iter_errors(obj):
                    invalid.append(f"{channel.topic} ({schema.name}): {err.message}")
        except Exception as e:  # a cut-off file ends in a partial record
            if not truncated_ok:
                raise
            truncated = repr(e)
    print(json.dumps({
        "messages": sum(by_topic.values()),
        "by_topic": dict(by_topic),
        "invalid": invalid[:20],
        "schemas": sorted(schemas),
        "truncated": truncated,
    }))
    return 1 if invalid else 0


if __name__ == "__main__":
    sys.exit(main())
