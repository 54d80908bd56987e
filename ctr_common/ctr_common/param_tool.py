"""`param`: list, get and set a running node's parameters through its rcl_interfaces parameter services, with
ros2cli's argument shapes (the environment has no ros2cli).

    ctr-run ctr_common param list driver
    ctr-run ctr_common param get driver timeout_s          # -> Double value is: 0.05
    ctr-run ctr_common param set controller force_limit_n 0.02

A value is read as YAML (true -> boolean, 3 -> integer, 0.5 -> double, [1.0, 2.0] -> double array, anything
else -> string); an integer given for a double parameter is set as that double.
"""
from __future__ import annotations

import argparse
import sys

from ctr_common.cli import ToolError, ToolSession, full_name, run_tool, split_ros_args
from ctr_common.msg_yaml import (NOT_SET, coerce_parameter, describe_parameter_value, fill_parameter_value,
                                 parameter_from_text, parameter_value_plain)
from ctr_common.service_tool import NoServer, call


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="param", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="verb", required=True)
    for verb, text in (("list", "the names of a node's parameters"), ("get", "a parameter's value"),
                       ("set", "set a parameter")):
        s = sub.add_parser(verb, help=text)
        s.add_argument("node_name", help="e.g. driver or /driver")
        if verb != "list":
            s.add_argument("parameter_name")
        if verb == "set":
            s.add_argument("value", help="YAML: true, 3, 0.5, [1.0, 2.0], text")
        s.add_argument("--timeout", type=float, default=5.0,
                       help="how long to wait for the node's parameter services, then for the answer [s]")
    return p


class ParameterClient:
    """The parameter services of one node (<node>/list_parameters, get_parameters, get_parameter_types,
    set_parameters)."""

    def __init__(self, s: ToolSession, node: str, timeout: float):
        self.s, self.node, self.timeout = s, node, timeout

    def _call(self, service: str, srv, request):
        try:
            return call(self.s, srv, f"{self.node}/{service}", request, self.timeout)
        except NoServer:
            nodes = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in self.s.node.get_node_names_and_namespaces())
            raise ToolError(f"node '{self.node}' not found or not answering within {self.timeout:g} s "
                            f"(nodes seen: {', '.join(nodes) or 'none'})") from None

    def names(self) -> list[str]:
        from rcl_interfaces.srv import ListParameters

        return sorted(self._call("list_parameters", ListParameters, ListParameters.Request()).result.names)

    def get(self, name: str) -> tuple[int, object]:
        from rcl_interfaces.srv import GetParameters

        values = self._call("get_parameters", GetParameters, GetParameters.Request(names=[name])).values
        return parameter_value_plain(values[0]) if values else (NOT_SET, None)

    def declared_type(self, name: str) -> int:
        from rcl_interfaces.srv import GetParameterTypes

        types = self._call("get_parameter_types", GetParameterTypes,
                           GetParameterTypes.Request(names=[name])).types
        return int(types[0]) if types else NOT_SET

    def set(self, name: str, code: int, value) -> tuple[bool, str]:
        from rcl_interfaces.msg import Parameter, ParameterValue
        from rcl_interfaces.srv import SetParameters

        p = Parameter(name=name, value=fill_parameter_value(ParameterValue(), code, value))
        results = self._call("set_parameters", SetParameters, SetParameters.Request(parameters=[p])).results
        return (bool(results[0].successful), results[0].reason) if results else (False, "no result")


def main(argv: list[str] | None = None) -> int:
    own, ros_argv = split_ros_args(sys.argv[1:] if argv is None else argv)
    a = _parser().parse_args(own)

    def body() -> int:
        if a.verb == "set":
            code, value = parameter_from_text(a.value)     # a bad value fails before any ROS set-up
        with ToolSession("ctr_param_tool", ros_argv) as s:
            client = ParameterClient(s, full_name(a.node_name), a.timeout)
            if a.verb == "list":
                for name in client.names():
                    print(f"  {name}")
                return 0
            if a.verb == "get":
                code, value = client.get(a.parameter_name)
                if code == NOT_SET:
                    raise ToolError(f"node '{client.node}' has no parameter '{a.parameter_name}' set "
                                    f"(param list {client.node} shows its parameters)")
                print(describe_parameter_value(code, value))
                return 0
            declared = client.declared_type(a.parameter_name)
            ok, reason = client.set(a.parameter_name, *coerce_parameter(code, value, declared))
            if not ok:
                raise ToolError(f"setting parameter '{a.parameter_name}' failed: {reason or 'refused by the node'}")
            print("Set parameter successful")
            return 0

    return run_tool("param", body)


if __name__ == "__main__":
    sys.exit(main())
