"""What the commands share: a hidden rclpy node on the caller's domain, discovery, types.

ros2cli's commands without a daemon run a node named `_ros2cli_<pid>` (a leading `_` hides it
from `ros2 node list`) and spin for a moment so that discovery can report the graph. Here
`settle` spins until another node has been seen and the graph has not changed for `spin_time`
seconds (at most `limit`), so a slow, loaded machine still sees every node and a quiet one
answers in about `spin_time`; `wait_for` waits for one named thing (a topic, a service). The
node has no parameter services and no /rosout publisher, so it adds nothing to what it lists.

Message and service types are resolved like ros2cli's (`rosidl_runtime_py.utilities`, when
the wheels have it; otherwise by importing `pkg.msg` / `pkg.srv`): `std_msgs/msg/String` or
the short `std_msgs/String`.
"""

import contextlib
import importlib
import os
import time

from . import CliError


@contextlib.contextmanager
def cli_node():
    """A hidden node and an executor on ROS_DOMAIN_ID; Ctrl-C ends the command quietly."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context, args=[])
    try:
        node = rclpy.create_node(
            f"_ros2cli_{os.getpid()}",
            context=context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        yield node, executor
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        context.try_shutdown()


def snapshot(node) -> tuple:
    return (
        tuple(sorted(node.get_node_names_and_namespaces())),
        tuple(node.get_topic_names_and_types()),
        tuple(node.get_service_names_and_types()),
    )


def settle(node, executor, spin_time: float = 0.5, limit: float = 5.0) -> None:
    """Spin until another node is seen and the graph has been unchanged for `spin_time` s, or
    `limit` s have passed (an empty graph: discovery can take seconds on a loaded machine)."""
    start = time.monotonic()
    last, since = snapshot(node), start
    while (now := time.monotonic()) - start < limit:
        if len(last[0]) > 1 and now - since >= spin_time:  # the first is this node
            break
        executor.spin_once(timeout_sec=0.05)
        current = snapshot(node)
        if current != last:
            last, since = current, time.monotonic()


def wait_for(executor, found, limit: float = 5.0):
    """Spin until `found()` gives something (returned) or `limit` s pass (None)."""
    deadline = time.monotonic() + limit
    while (result := found()) is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return result


def call(node, executor, srv_type, name: str, request, missing: str = "", wait: float = 5.0,
         timeout: float = 10.0):  # fmt: skip
    """The response of service `name`; CliError (`missing`, when given) when it is not there
    within `wait` s, or when it does not answer within `timeout` s."""
    client = node.create_client(srv_type, name)
    if wait_for(executor, lambda: client.service_is_ready() or None, wait) is None:
        raise CliError(missing or f"service {name} is not available (waited {wait:g} s)")
    future = client.call_async(request)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    if not future.done():
        raise CliError(f"service {name} did not answer within {timeout:g} s")
    return future.result()


def absolute(name: str) -> str:
    """A topic or service name as ros2cli expands it for a node in the root namespace."""
    return name if name.startswith("/") else "/" + name


def is_hidden(name: str) -> bool:
    """ROS's rule: a name with a token starting with `_` is hidden."""
    return any(token.startswith("_") for token in name.split("/"))


def interface(name: str, kind: str):
    """The Python class of `pkg/KIND/Type` (or `pkg/Type`); CliError naming the expected form."""
    parts = name.split("/")
    if len(parts) == 2:
        parts.insert(1, kind)
    example = "std_msgs/msg/String" if kind == "msg" else "std_srvs/srv/Trigger"
    if len(parts) != 3 or parts[1] != kind or not all(parts):
        raise CliError(
            f"The passed {'message' if kind == 'msg' else 'service'} type is invalid: "
            f"{name!r} (expected PACKAGE/{kind}/TYPE, e.g. {example})"
        )
    package, _, type_name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
        return getattr(module, type_name)
    except (ImportError, AttributeError):
        raise CliError(
            f"The passed {'message' if kind == 'msg' else 'service'} type is invalid: {name!r} "
            f"(no {type_name} in the Python package {package}.{kind} of this environment)"
        ) from None


def message_class(name: str):
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        return interface(name, "msg")
    try:
        return get_message(name)
    except (AttributeError, ModuleNotFoundError, ValueError):
        return interface(name, "msg")  # raises with the reason


def service_class(name: str):
    try:
        from rosidl_runtime_py.utilities import get_service
    except ImportError:
        return interface(name, "srv")
    try:
        return get_service(name)
    except (AttributeError, ModuleNotFoundError, ValueError):
        return interface(name, "srv")
