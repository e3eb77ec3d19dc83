"""Reads an openvln recording with the `mcap` package and validates every JSON message against
the JSON Schema of its channel, and every `foxglove.*` message also against Foxglove's own
published definition of that schema (the `foxglove-schemas-protobuf` package: every field name
and type, parsed by protobuf's JSON mapping, which refuses unknown fields and wrong types).
Prints {"messages": N, "by_topic": {...}, "invalid": [...], "schemas": [...], "official":
{schema: messages checked}} as JSON; exits 1 if a message is invalid or undecodable.

A recording cut off by a crash has no summary: it is read linearly (NonSeekingReader) up to its
last complete chunk, with `--truncated-ok`.
"""

import json
import sys
from collections import Counter

import importlib

import jsonschema
from google.protobuf import json_format
from google.protobuf.duration_pb2 import Duration
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.reader import NonSeekingReader


def _repeated(field) -> bool:
    rep = getattr(field, "is_repeated", None)
    return rep if rep is not None else field.label == field.LABEL_REPEATED


def _proto_json(value, descriptor):
    """Foxglove's JSON encoding is protobuf's JSON mapping but for times, which it writes as
    {sec, nsec}: those become protobuf's strings; everything else is left for the parser."""
    if descriptor.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
        if isinstance(value, dict) and set(value) <= {"sec", "nsec"}:
            t = Timestamp() if descriptor.full_name.endswith("Timestamp") else Duration()
            t.seconds, t.nanos = value.get("sec", 0), value.get("nsec", 0)
            return t.ToJsonString()
        return value
    if not isinstance(value, dict):
        return value
    out = {}
    for key, v in value.items():
        field = descriptor.fields_by_name.get(key) or descriptor.fields_by_camelcase_name.get(key)
        if field is None or field.message_type is None:
            out[key] = v
        elif _repeated(field) and isinstance(v, list):
            out[key] = [_proto_json(x, field.message_type) for x in v]
        else:
            out[key] = _proto_json(v, field.message_type)
    return out


def official_check(name: str, obj) -> str | None:
    """None if `obj` fits Foxglove's published schema `name` (foxglove.X), else why not."""
    short = name.split(".", 1)[1]
    module = importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2")
    message = getattr(module, short)()
    try:
        json_format.ParseDict(_proto_json(obj, message.DESCRIPTOR), message)
    except (json_format.ParseError, ValueError, TypeError) as e:
        return str(e)
    return None


def main() -> int:
    path = sys.argv[1]
    truncated_ok = "--truncated-ok" in sys.argv[2:]
    by_topic: Counter = Counter()
    invalid = []
    validators = {}
    schemas = set()
    official: Counter = Counter()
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
                if schema.name.startswith("foxglove."):
                    why = official_check(schema.name, obj)
                    if why is not None:
                        invalid.append(f"{channel.topic} (Foxglove's {schema.name}): {why}")
                    official[schema.name] += 1
        except Exception as e:  # a cut-off file ends in a partial record
            if not truncated_ok:
                raise
            truncated = repr(e)
    print(json.dumps({
        "messages": sum(by_topic.values()),
        "by_topic": dict(by_topic),
        "invalid": invalid[:20],
        "schemas": sorted(schemas),
        "official": dict(official),
        "truncated": truncated,
    }))
    return 1 if invalid else 0


if __name__ == "__main__":
    sys.exit(main())
