"""Messages to and from YAML for the command-line tools (`topic pub`, `topic echo`, `service call`, `param`).

The environment has no rosidl_runtime_py (ros2cli's helper for this), so this module does what its
set_message_fields / message_to_yaml do, for any generated message class: it walks the field table every
rosidl-generated Python class carries (``get_fields_and_field_types()``: field name -> IDL type string such as
``double``, ``sequence<uint8>``, ``string<=10``, ``double[3]`` or ``geometry_msgs/Vector3``) and sets or reads the
fields with getattr / setattr.

Plain module: no rclpy import (the interface packages it imports are generated code).  Every user error -- an
unknown field, a value of the wrong type or out of range, a malformed type name or YAML text -- raises
``ValueError`` with the field's path in the message, so a tool can print it and exit instead of a traceback.
"""
from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Mapping

import yaml

# IDL integer types and their ranges (inclusive)
_INT_RANGES = {
    "int8": (-2 ** 7, 2 ** 7 - 1), "uint8": (0, 2 ** 8 - 1), "int16": (-2 ** 15, 2 ** 15 - 1),
    "uint16": (0, 2 ** 16 - 1), "int32": (-2 ** 31, 2 ** 31 - 1), "uint32": (0, 2 ** 32 - 1),
    "int64": (-2 ** 63, 2 ** 63 - 1), "uint64": (0, 2 ** 64 - 1), "octet": (0, 255), "byte": (0, 255),
}
_FLOATS = {"float": 3.4028234663852886e38, "double": math.inf, "float32": 3.4028234663852886e38,
           "float64": math.inf}
_TIME_TYPE = "builtin_interfaces/Time"


# --------------------------------------------------------------------------------------------- type names
def split_type_name(type_name: str, kind: str = "msg") -> tuple[str, str, str]:
    """'sensor_msgs/msg/JointState' (or ros2cli's short 'sensor_msgs/JointState') -> (package, kind, name).

    ``kind`` is 'msg' or 'srv': a name of the other kind is refused, naming what was expected."""
    parts = type_name.strip().split("/")
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != kind:
        raise ValueError(f"type '{type_name}' is not a {kind} type name like "
                         f"'{'std_msgs/msg/Bool' if kind == 'msg' else 'std_srvs/srv/Trigger'}'")
    return parts[0], parts[1], parts[2]


def import_interface(type_name: str, kind: str = "msg"):
    """The generated class of a message or service type name (split_type_name); ValueError if there is none."""
    pkg, knd, name = split_type_name(type_name, kind)
    try:
        cls = getattr(importlib.import_module(f"{pkg}.{knd}"), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"unknown {kind} type '{type_name}': no {name} in the Python module {pkg}.{knd}") from exc
    return cls


def _field_class(idl_type: str):
    """The class of a nested message field type 'pkg/Name' (the form get_fields_and_field_types gives)."""
    pkg, name = idl_type.split("/")
    return import_interface(f"{pkg}/msg/{name}")


def _parse_container(idl_type: str) -> tuple[str, int | None, bool]:
    """IDL type -> (element type, bound or length or None, is_array); ('double', None, False) for a scalar.

    'double[3]' -> ('double', 3, True) fixed length; 'sequence<double>' -> ('double', None, True);
    'sequence<double, 5>' -> ('double', 5, True) at most 5."""
    if idl_type.startswith("sequence<") and idl_type.endswith(">"):
        inner = idl_type[len("sequence<"):-1]
        if "," in inner:
            inner, bound = inner.rsplit(",", 1)
            return inner.strip(), int(bound), True
        return inner, None, True
    if idl_type.endswith("]") and "[" in idl_type:
        inner, n = idl_type[:-1].split("[", 1)
        return inner, int(n), True
    return idl_type, None, False


# --------------------------------------------------------------------------------------------- YAML -> message
def parse_yaml_mapping(text: str, what: str = "values") -> dict:
    """The YAML text of a message's values ('{data: true}', '' or '{}' for defaults) as a dict."""
    try:
        v = yaml.safe_load(text) if text and text.strip() else {}
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at column {mark.column + 1}" if mark is not None and mark.line == 0 else (
            f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else "")
        raise ValueError(f"{what}: not valid YAML ({getattr(exc, 'problem', None) or exc}{where}): "
                         f"{text!r}") from exc
    if v is None:
        v = {}
    if not isinstance(v, Mapping):
        raise ValueError(f"{what}: expected a YAML mapping like '{{field: value}}', got {type(v).__name__} {v!r}")
    return dict(v)


def _scalar(base: str, value, path: str):
    """A YAML value checked and converted for one scalar IDL type (ValueError naming the field otherwise)."""
    if base == "boolean":
        if not isinstance(value, bool):
            raise ValueError(f"field '{path}' is a boolean: expected true or false, got {value!r}")
        return value
    if base in _INT_RANGES:
        if isinstance(value, bytes) and len(value) == 1 and base in ("octet", "byte"):
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"field '{path}' is an integer ({base}): got {type(value).__name__} {value!r}")
        lo, hi = _INT_RANGES[base]
        if not lo <= value <= hi:
            raise ValueError(f"field '{path}' ({base}) must be in [{lo}, {hi}], got {value}")
        return bytes([value]) if base in ("octet", "byte") else value
    if base in _FLOATS:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"field '{path}' is a number ({base}): got {type(value).__name__} {value!r}")
        value = float(value)
        if math.isfinite(value) and abs(value) > _FLOATS[base]:
            raise ValueError(f"field '{path}' ({base}) must be within +-{_FLOATS[base]:.6g}, got {value!r}")
        return value
    if base == "char":
        if isinstance(value, str) and len(value) == 1:
            return value
        raise ValueError(f"field '{path}' is a char: expected one character, got {value!r}")
    if base.startswith(("string", "wstring")):
        if not isinstance(value, str):
            raise ValueError(f"field '{path}' is a string: got {type(value).__name__} {value!r} "
                             f"(quote it: '\"{value}\"')")
        if "<=" in base and len(value) > int(base.split("<=")[1]):
            raise ValueError(f"field '{path}' ({base}) holds at most {base.split('<=')[1]} characters")
        return value
    raise ValueError(f"field '{path}': unsupported IDL type '{base}'")


def _element(base: str, value, path: str, now_ns):
    """One value of IDL type ``base``: a nested message (from a mapping) or a scalar."""
    if "/" in base:
        msg = _field_class(base)()
        if base == _TIME_TYPE and value == "now":
            return _time_now(msg, now_ns, path)
        if not isinstance(value, Mapping):
            raise ValueError(f"field '{path}' is a {base}: expected a mapping of its fields, got {value!r}")
        fill_message(msg, value, now_ns=now_ns, _path=path)
        return msg
    return _scalar(base, value, path)


def _time_now(msg, now_ns, path: str):
    if now_ns is None:
        raise ValueError(f"field '{path}': 'now' is not available here")
    t = int(now_ns())
    msg.sec, msg.nanosec = t // 1_000_000_000, t % 1_000_000_000
    return msg


def fill_message(msg, values: Mapping, now_ns: Callable[[], int] | None = None, _path: str = ""):
    """Set the fields of ``msg`` (an instance of a generated message class) from ``values`` (a mapping of field
    name to value, nested mappings for nested messages, lists for arrays and sequences); return ``msg``.

    Fields not named keep their defaults.  A builtin_interfaces/Time field given the string ``now`` gets
    ``now_ns()`` [ns since the epoch] (e.g. '{header: {stamp: now}}', ros2cli's convention).  Integers are
    accepted for float fields; everything else must have the field's type (no silent bool -> int, float ->
    int or number -> string).  ValueError names the field's path (e.g. 'header.stamp.sec')."""
    fields = msg.get_fields_and_field_types()
    if not isinstance(values, Mapping):
        raise ValueError(f"'{_path or type(msg).__name__}' is a message: expected a mapping, got {values!r}")
    for key, value in values.items():
        path = f"{_path}.{key}" if _path else str(key)
        if key not in fields:
            raise ValueError(f"{type(msg).__name__} has no field '{path}'; its fields: {', '.join(fields)}")
        base, n, is_array = _parse_container(fields[key])
        if not is_array:
            setattr(msg, key, _element(base, value, path, now_ns))
            continue
        if isinstance(value, (str, bytes)) and base not in ("octet", "byte", "uint8"):
            raise ValueError(f"field '{path}' is a list ({fields[key]}): got {value!r}")
        if not isinstance(value, (list, tuple, bytes)):
            raise ValueError(f"field '{path}' is a list ({fields[key]}): got {type(value).__name__} {value!r}")
        fixed = fields[key].endswith("]")
        if n is not None and (len(value) != n if fixed else len(value) > n):
            raise ValueError(f"field '{path}' ({fields[key]}) takes {'exactly' if fixed else 'at most'} {n} "
                             f"items, got {len(value)}")
        setattr(msg, key, [_element(base, v, f"{path}[{i}]", now_ns) for i, v in enumerate(value)])
    return msg


def message_from_yaml(cls, text: str, now_ns: Callable[[], int] | None = None):
    """A new ``cls`` message with the fields given by the YAML mapping ``text`` (fill_message)."""
    return fill_message(cls(), parse_yaml_mapping(text, f"{cls.__name__} values"), now_ns=now_ns)


# --------------------------------------------------------------------------------------------- message -> YAML
def to_plain(msg, truncate: int | None = None, no_arrays: bool = False):
    """A message as nested dicts (fields in their declared order), lists and Python scalars.

    ``truncate``: lists longer than that keep their first ``truncate`` items and a last item '...';
    ``no_arrays``: lists are replaced by '<sequence type: N items>' (ros2cli echo's --no-arr)."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {k: to_plain(getattr(msg, k), truncate, no_arrays) for k in msg.get_fields_and_field_types()}
    if isinstance(msg, bytes) and len(msg) == 1:
        return msg[0]
    if isinstance(msg, (bytes, bytearray, list, tuple)) or (hasattr(msg, "tolist") and getattr(msg, "ndim", 0)):
        items = list(msg)
        if no_arrays:
            return f"<sequence: {len(items)} items>"
        cut = truncate is not None and len(items) > truncate
        out = [to_plain(v, truncate, no_arrays) for v in (items[:truncate] if cut else items)]
        return out + ["..."] if cut else out
    if type(msg).__name__ == "array":       # array.array of a sequence<number>
        return to_plain(msg.tolist(), truncate, no_arrays)
    if hasattr(msg, "item"):                 # numpy scalar
        return msg.item()
    return msg


def to_yaml(msg, truncate: int | None = 128, no_arrays: bool = False) -> str:
    """A message as block YAML (ros2cli echo's form), lists truncated as to_plain does; a string stays on one
    line, however long (for grep)."""
    return yaml.safe_dump(to_plain(msg, truncate, no_arrays), sort_keys=False, default_flow_style=False,
                          allow_unicode=True, width=2 ** 31 - 1).rstrip("\n")


# --------------------------------------------------------------------------------------------- parameters
# rcl_interfaces/msg/ParameterType's constants and the ParameterValue field each type's value lives in
PARAMETER_FIELDS = {1: ("bool_value", "Boolean"), 2: ("integer_value", "Integer"), 3: ("double_value", "Double"),
                    4: ("string_value", "String"), 5: ("byte_array_value", "Byte array"),
                    6: ("bool_array_value", "Boolean array"), 7: ("integer_array_value", "Integer array"),
                    8: ("double_array_value", "Double array"), 9: ("string_array_value", "String array")}
NOT_SET = 0


def parameter_from_text(text: str):
    """(ParameterType code, Python value) of a `param set` value given as YAML, as ros2cli reads it: true/false
    -> bool, 3 -> integer, 3.0 -> double, anything else -> string; a list of one of these -> that array
    (integers and doubles mixed -> double array).  A YAML mapping, or text YAML cannot read, is a string."""
    try:
        v = yaml.safe_load(text)
    except yaml.YAMLError:
        return 4, text
    scalar = _parameter_scalar(v)
    if scalar is not None:
        return scalar
    if isinstance(v, list):
        kinds = {_parameter_scalar(x)[0] if _parameter_scalar(x) else None for x in v}
        if not v:
            raise ValueError("an empty list has no parameter type; ROS parameters cannot be set to []")
        if kinds == {1}:
            return 6, list(v)
        if kinds <= {2, 3}:
            return (7, list(v)) if kinds == {2} else (8, [float(x) for x in v])
        if kinds == {4}:
            return 9, list(v)
        raise ValueError(f"a parameter array holds one type (booleans, numbers or strings), got {text!r}")
    if v is None:
        raise ValueError(f"{text!r} is YAML's null, not a parameter value (quote it to set a string: '\"{text}\"')")
    return 4, text


def _parameter_scalar(v):
    if isinstance(v, bool):
        return 1, v
    if isinstance(v, int):
        return 2, v
    if isinstance(v, float):
        return 3, v
    if isinstance(v, str):
        return 4, v
    return None


def coerce_parameter(code: int, value, declared: int):
    """(code, value) converted to the ``declared`` type where that loses nothing: an integer (array) given for
    a double (array) parameter becomes a double (array), as a user typing `param set ... timeout_s 1` means.
    Any other pairing is returned unchanged (the node then refuses a wrong type with its own reason)."""
    if code == 2 and declared == 3:
        return 3, float(value)
    if code == 7 and declared == 8:
        return 8, [float(x) for x in value]
    return code, value


def parameter_value_plain(pv) -> tuple[int, object]:
    """(type code, Python value) of an rcl_interfaces/msg/ParameterValue (arrays as lists)."""
    if pv.type not in PARAMETER_FIELDS:
        return NOT_SET, None
    return pv.type, to_plain(getattr(pv, PARAMETER_FIELDS[pv.type][0]))


def fill_parameter_value(pv, code: int, value):
    """Set an rcl_interfaces/msg/ParameterValue ``pv`` to (code, value); return it."""
    pv.type = code
    field = PARAMETER_FIELDS[code][0]
    setattr(pv, field, [bytes([b]) for b in value] if code == 5 else value)
    return pv


def describe_parameter_value(code: int, value) -> str:
    """ros2cli's `param get` line: 'Double value is: 0.05', 'Parameter not set.' for NOT_SET."""
    if code == NOT_SET:
        return "Parameter not set."
    return f"{PARAMETER_FIELDS[code][1]} value is: {value}"
