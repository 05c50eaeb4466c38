"""A message as `ros2 topic echo` prints it: rosidl_runtime_py's message_to_yaml, re-done.

The wheels have no rosidl_runtime_py, so this follows its `message_to_ordereddict` and
`message_to_yaml`: fields in declaration order; `byte` fields (and `byte` sequences) as the
characters of their bytes (DiagnosticStatus's level 0 prints `"\\0"`); strings and sequences
longer than `truncate_length` cut there and ended by `...` (`'...'` as a last list item: an
Image's data); with `no_arr`, every sequence or array as `'<sequence type: uint8, length: N>'`
(`<array type: double[9]>` for a fixed-size one), with `no_str`, every string as
`'<string length: <N>>'`; numbers as Python numbers (numpy's and array.array's items too).
The YAML is PyYAML's block style (flow style on request) with unbounded width, as ros2cli's.
"""

import array
import re
import sys

import numpy as np
import yaml

SEQUENCE = re.compile(r"sequence<([^,>]+)(?:, (\d+))?>$")
ARRAY = re.compile(r"(.+)\[(\d+)\]$")


class _Dumper(yaml.SafeDumper):
    """Dicts in insertion (field) order, as rosidl_runtime_py's OrderedDict representer."""


def _represent_dict(dumper, data):
    return dumper.represent_mapping("tag:yaml.org,2002:map", data.items())


_Dumper.add_representer(dict, _represent_dict)


def _type_name(name: str) -> str:
    """`diagnostic_msgs/KeyValue` -> `diagnostic_msgs/msg/KeyValue`; basic types unchanged."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _abbreviate(value, field_type: str) -> str:
    if match := SEQUENCE.match(field_type):
        inner, bound = match.groups()
        if bound:
            return f"<sequence type: {_type_name(inner)}[{bound}], length: {len(value)}>"
        return f"<sequence type: {_type_name(inner)}, length: {len(value)}>"
    inner, size = ARRAY.match(field_type).groups()
    return f"<array type: {_type_name(inner)}[{size}]>"


def convert(value, field_type: str = "", truncate_length=None, no_arr=False, no_str=False):
    """A field's value as plain Python data, truncated and abbreviated like ros2cli's."""
    if isinstance(value, bytes):
        text = "".join(chr(c) for c in value[:truncate_length])
        return (
            text + "..." if truncate_length is not None and len(value) > truncate_length else text
        )
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, array.array | list | tuple | np.ndarray):
        if no_arr and field_type:
            return _abbreviate(value, field_type)
        inner = SEQUENCE.match(field_type) or ARRAY.match(field_type)
        item_type = inner.group(1) if inner else ""
        items = [
            convert(v, item_type, truncate_length, no_arr, no_str) for v in value[:truncate_length]
        ]
        if truncate_length is not None and len(value) > truncate_length:
            items.append("...")
        return items
    if hasattr(value, "get_fields_and_field_types"):
        return to_dict(value, truncate_length, no_arr, no_str)
    if isinstance(value, np.generic):
        return value.item()
    return value


def to_dict(msg, truncate_length=None, no_arr=False, no_str=False) -> dict:
    return {
        name: convert(getattr(msg, name), field_type, truncate_length, no_arr, no_str)
        for name, field_type in msg.get_fields_and_field_types().items()
    }


def message_to_yaml(msg, truncate_length=None, no_arr=False, no_str=False, flow_style=False):
    """The YAML `ros2 topic echo` prints for `msg` (a message, or one field's value)."""
    data = convert(msg, "", truncate_length, no_arr, no_str)
    return yaml.dump(
        data, Dumper=_Dumper, allow_unicode=True, width=sys.maxsize, default_flow_style=flow_style
    )
