"""ctr_common.msg_yaml: YAML values into messages (topic pub, service call), messages into YAML (echo), and
parameter values (param get / set).  Expectations are messages built by hand with the generated constructors,
and the constants of rcl_interfaces/msg/ParameterType."""
import math

import numpy as np
import pytest
import yaml

pytest.importorskip("std_msgs")

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Vector3
from rcl_interfaces.msg import ParameterType, ParameterValue
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Bool, Byte, Header, Int8, String, UInt8MultiArray

from ctr_common import msg_yaml as my
from ctr_msgs.srv import SetMode


# ------------------------------------------------------------------------------------------- type names
def test_type_names_long_and_short():
    assert my.split_type_name("std_msgs/msg/Bool") == ("std_msgs", "msg", "Bool")
    assert my.split_type_name("std_msgs/Bool") == ("std_msgs", "msg", "Bool")
    assert my.import_interface("std_msgs/msg/Bool") is Bool
    assert my.import_interface("ctr_msgs/srv/SetMode", "srv") is SetMode


@pytest.mark.parametrize("bad, kind, text", [
    ("Bool", "msg", "not a msg type name"), ("std_msgs/srv/Bool", "msg", "not a msg type name"),
    ("ctr_msgs/msg/SetMode", "srv", "not a srv type name"), ("std_msgs/msg/Nope", "msg", "no Nope in"),
    ("no_such_pkg/msg/X", "msg", "unknown msg type"), ("a//b", "msg", "not a msg type name")])
def test_bad_type_names_are_named(bad, kind, text):
    with pytest.raises(ValueError, match=text):
        my.import_interface(bad, kind)


# ------------------------------------------------------------------------------------------- YAML -> message
def test_fill_scalars_nested_and_sequences():
    m = my.message_from_yaml(JointState, "{header: {frame_id: base, stamp: {sec: 3, nanosec: 7}}, "
                                         "name: [stage_x, stage_y], velocity: [0.001, -2]}")
    want = JointState(header=Header(frame_id="base", stamp=Time(sec=3, nanosec=7)), name=["stage_x", "stage_y"],
                      velocity=[0.001, -2.0])
    assert m == want
    assert my.message_from_yaml(Bool, "{data: true}") == Bool(data=True)
    assert my.message_from_yaml(Bool, "") == Bool() and my.message_from_yaml(Bool, "{}") == Bool()
    r = my.message_from_yaml(SetMode.Request, "{mode: 2, vessel_direction: {x: 1, y: 0.5}}")
    assert r == SetMode.Request(mode=2, vessel_direction=Vector3(x=1.0, y=0.5, z=0.0))


def test_fixed_arrays_bytes_and_time_now():
    k = list(range(9))
    m = my.message_from_yaml(CameraInfo, f"{{k: {k}}}")
    assert np.array_equal(m.k, np.arange(9.0))
    with pytest.raises(ValueError, match=r"'k' \(double\[9\]\) takes exactly 9 items, got 3"):
        my.message_from_yaml(CameraInfo, "{k: [1, 2, 3]}")
    assert my.message_from_yaml(Image, "{data: [1, 2, 255]}").data.tolist() == [1, 2, 255]
    assert my.message_from_yaml(Byte, "{data: 7}") == Byte(data=b"\x07")
    js = my.message_from_yaml(JointState, "{header: {stamp: now}}", now_ns=lambda: 12 * 10 ** 9 + 345)
    assert (js.header.stamp.sec, js.header.stamp.nanosec) == (12, 345)
    with pytest.raises(ValueError, match="'header.stamp': 'now' is not available"):
        my.message_from_yaml(JointState, "{header: {stamp: now}}")


@pytest.mark.parametrize("cls, text, message", [
    (Bool, "{dat: true}", "Bool has no field 'dat'; its fields: data"),
    (JointState, "{header: {frame: x}}", "Header has no field 'header.frame'"),
    (Bool, "{data: 1}", "field 'data' is a boolean: expected true or false, got 1"),
    (Int8, "{data: 200}", r"field 'data' \(int8\) must be in \[-128, 127\], got 200"),
    (Int8, "{data: 1.5}", r"field 'data' is an integer \(int8\): got float 1.5"),
    (Int8, "{data: true}", r"field 'data' is an integer \(int8\): got bool True"),
    (String, "{data: 5}", "field 'data' is a string: got int 5"),
    (JointState, "{velocity: 0.1}", r"field 'velocity' is a list \(sequence<double>\): got float 0.1"),
    (JointState, "{name: [a, 3]}", r"field 'name\[1\]' is a string"),
    (JointState, "{velocity: [a]}", r"field 'velocity\[0\]' is a number \(double\): got str 'a'"),
    (JointState, "{header: 3}", "field 'header' is a std_msgs/Header: expected a mapping"),
    (Bool, "[true]", "expected a YAML mapping"),
    (Bool, "{data: [}", "not valid YAML"),
    (UInt8MultiArray, "{data: [256]}", r"field 'data\[0\]' \(uint8\) must be in \[0, 255\]"),
])
def test_user_errors_name_the_field(cls, text, message):
    with pytest.raises(ValueError, match=message):
        my.message_from_yaml(cls, text)


def test_float32_range_and_non_finite():
    from std_msgs.msg import Float32

    with pytest.raises(ValueError, match=r"\(float\) must be within"):
        my.message_from_yaml(Float32, "{data: 1.0e+39}")
    assert math.isinf(my.message_from_yaml(Float32, "{data: .inf}").data)


# ------------------------------------------------------------------------------------------- message -> YAML
def test_to_yaml_round_trips_and_truncates():
    js = JointState(header=Header(frame_id="f", stamp=Time(sec=1, nanosec=2)), name=["a", "b"],
                    position=[0.5, -1.0])
    doc = yaml.safe_load(my.to_yaml(js))
    assert doc == {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "f"}, "name": ["a", "b"],
                   "position": [0.5, -1.0], "velocity": [], "effort": []}
    assert list(doc) == ["header", "name", "position", "velocity", "effort"]     # declared order
    assert my.message_from_yaml(JointState, my.to_yaml(js)) == js                 # echo's output is pub's input
    img = Image(data=bytes(range(200)))
    assert my.to_plain(img, truncate=3)["data"] == [0, 1, 2, "..."]
    assert my.to_plain(img, no_arrays=True)["data"] == "<sequence: 200 items>"
    assert my.to_plain(CameraInfo(k=np.arange(9.0)))["k"] == list(range(9))
    assert my.to_plain(Byte(data=b"\x09")) == {"data": 9}


# ------------------------------------------------------------------------------------------- parameters
def test_parameter_codes_are_rcl_interfaces():
    codes = {"bool_value": ParameterType.PARAMETER_BOOL, "integer_value": ParameterType.PARAMETER_INTEGER,
             "double_value": ParameterType.PARAMETER_DOUBLE, "string_value": ParameterType.PARAMETER_STRING,
             "byte_array_value": ParameterType.PARAMETER_BYTE_ARRAY,
             "bool_array_value": ParameterType.PARAMETER_BOOL_ARRAY,
             "integer_array_value": ParameterType.PARAMETER_INTEGER_ARRAY,
             "double_array_value": ParameterType.PARAMETER_DOUBLE_ARRAY,
             "string_array_value": ParameterType.PARAMETER_STRING_ARRAY}
    assert {field: code for code, (field, _) in my.PARAMETER_FIELDS.items()} == codes
    assert my.NOT_SET == ParameterType.PARAMETER_NOT_SET


@pytest.mark.parametrize("text, want", [
    ("true", (1, True)), ("3", (2, 3)), ("0.05", (3, 0.05)), ("hello", (4, "hello")), ("'3'", (4, "3")),
    ("[true, false]", (6, [True, False])), ("[1, 2]", (7, [1, 2])), ("[1, 2.5]", (8, [1.0, 2.5])),
    ("[a, b]", (9, ["a", "b"])), ("{a: 1}", (4, "{a: 1}")), ("a: [", (4, "a: [")),
])
def test_parameter_from_text(text, want):
    assert my.parameter_from_text(text) == want


@pytest.mark.parametrize("text, message", [("[]", "empty list"), ("[1, a]", "holds one type"),
                                           ("null", "YAML's null")])
def test_parameter_from_text_refuses(text, message):
    with pytest.raises(ValueError, match=message):
        my.parameter_from_text(text)


def test_parameter_values_in_and_out():
    assert my.coerce_parameter(2, 1, ParameterType.PARAMETER_DOUBLE) == (3, 1.0)
    assert my.coerce_parameter(7, [1, 2], ParameterType.PARAMETER_DOUBLE_ARRAY) == (8, [1.0, 2.0])
    assert my.coerce_parameter(2, 1, ParameterType.PARAMETER_STRING) == (2, 1)     # the node refuses it
    pv = my.fill_parameter_value(ParameterValue(), 8, [1.0, 2.0])
    assert pv.type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(pv.double_array_value) == [1.0, 2.0]
    assert my.parameter_value_plain(pv) == (8, [1.0, 2.0])
    assert my.parameter_value_plain(ParameterValue(type=3, double_value=0.05)) == (3, 0.05)
    assert my.parameter_value_plain(ParameterValue()) == (0, None)
    pb = my.fill_parameter_value(ParameterValue(), 5, [1, 2])
    assert pb.byte_array_value == [b"\x01", b"\x02"] and my.parameter_value_plain(pb) == (5, [1, 2])
    assert my.describe_parameter_value(3, 0.05) == "Double value is: 0.05"
    assert my.describe_parameter_value(0, None) == "Parameter not set."
