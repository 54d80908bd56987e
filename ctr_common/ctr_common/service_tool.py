"""`service`: list services and call one, with ros2cli's argument shapes (the environment has no ros2cli).

    ctr-run ctr_common service list [-t]
    ctr-run ctr_common service call controller/set_mode ctr_msgs/srv/SetMode '{mode: 1}'

The request is a YAML mapping of the request's fields (ctr_common.msg_yaml); the response prints as YAML.
"""
from __future__ import annotations

import argparse
import sys

from ctr_common.cli import (ToolError, ToolSession, WaitTimeout, add_list_verb, full_name, print_list, run_tool,
                            split_ros_args)
from ctr_common.msg_yaml import import_interface, message_from_yaml, to_plain, to_yaml


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="service", description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = p.add_subparsers(dest="verb", required=True)
    add_list_verb(sub, "services")
    pc = sub.add_parser("call", help="call a service once and print its response")
    pc.add_argument("service_name")
    pc.add_argument("service_type", help="e.g. ctr_msgs/srv/SetMode")
    pc.add_argument("values", nargs="?", default="{}", help="YAML mapping of the request, e.g. '{mode: 1}'")
    pc.add_argument("--timeout", type=float, default=10.0,
                    help="how long to wait for the service, then for its response [s]")
    return p


class NoServer(ToolError):
    """No server of the service appeared within the timeout."""


def wait_for_server(s: ToolSession, client, name: str, type_name: str, timeout: float) -> None:
    """Spin until ``client``'s service is ready.  ToolError as soon as the graph shows the name with another
    type (such a client never matches; the graph lists the client's own type too), NoServer at the timeout."""
    def ready() -> bool:
        if client.service_is_ready():
            return True
        others = [t for t in dict(s.node.get_service_names_and_types()).get(name, []) if t != type_name]
        if others:
            raise ToolError(f"service '{name}' has type {', '.join(others)}, not {type_name}")
        return False

    try:
        s.spin_until(ready, timeout, f"service '{name}'")
    except WaitTimeout:
        raise NoServer(f"no service '{name}' within {timeout:g} s (service list shows the services)") from None


def call(s: ToolSession, cls, name: str, request, timeout: float):
    """Call service ``name`` of class ``cls`` with ``request``; its response (ToolError if none in time)."""
    client = s.node.create_client(cls, name)
    wait_for_server(s, client, name, _type_name(cls), timeout)
    future = client.call_async(request)
    s.spin_until(future.done, timeout, f"response from '{name}'")
    if future.exception() is not None:
        raise ToolError(f"'{name}' failed: {future.exception()}")
    return future.result()


def _type_name(cls) -> str:
    """'pkg/srv/Name' of a generated service class."""
    return f"{cls.__module__.split('.')[0]}/srv/{cls.__name__}"


def main(argv: list[str] | None = None) -> int:
    own, ros_argv = split_ros_args(sys.argv[1:] if argv is None else argv)
    a = _parser().parse_args(own)

    def body() -> int:
        if a.verb == "call":
            cls = import_interface(a.service_type, "srv")
            request = message_from_yaml(cls.Request, a.values)    # bad values fail before any ROS set-up
        with ToolSession("ctr_service_tool", ros_argv) as s:
            if a.verb == "list":
                return print_list(s, s.node.get_service_names_and_types, a)
            name = full_name(a.service_name)
            print(f"requester: making request: {to_plain(request)}", flush=True)
            response = call(s, cls, name, request, a.timeout)
            print("response:", to_yaml(response), sep="\n", flush=True)
            return 0

    return run_tool("service", body)


if __name__ == "__main__":
    sys.exit(main())
