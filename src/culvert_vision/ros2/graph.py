"""A private ROS 2 graph for this process: an rclpy context, its nodes and an executor thread.

Nothing here touches rclpy's global default context, so a test, a CLI command and a library
user each get their own graph and shut it down cleanly.
"""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any, TypeVar

import rclpy
from rclpy.context import Context
from rclpy.executors import (
    ExternalShutdownException,
    MultiThreadedExecutor,
    ShutdownException,
)
from rclpy.node import Node

T = TypeVar("T")
_log = logging.getLogger(__name__)


def set_localhost_discovery() -> None:
    """Keep DDS discovery on this machine (Jazzy+: ROS_AUTOMATIC_DISCOVERY_RANGE; older:
    ROS_LOCALHOST_ONLY). Must run before the context is initialised."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")


class RosGraph:
    """An rclpy context with a multi-threaded executor spinning in a daemon thread.

    ``domain_id`` None takes ``ROS_DOMAIN_ID`` (or 0). Use as a context manager, or call
    :meth:`start` and :meth:`close`.
    """

    def __init__(
        self, domain_id: int | None = None, *, localhost_only: bool = True, num_threads: int = 6
    ) -> None:
        if domain_id is not None and not 0 <= domain_id <= 232:
            raise ValueError(f"ROS domain id must be in [0, 232], got {domain_id}")
        self.domain_id = domain_id
        self.localhost_only = localhost_only
        self.num_threads = num_threads
        self.context: Context | None = None
        self.executor: MultiThreadedExecutor | None = None
        self._thread: threading.Thread | None = None
        self._nodes: list[Node] = []
        self._stopping = False

    def start(self) -> RosGraph:
        if self.context is not None:
            return self
        if self.localhost_only:
            set_localhost_discovery()
        ctx = Context()
        kwargs: dict[str, Any] = {"context": ctx}
        if self.domain_id is not None:
            kwargs["domain_id"] = self.domain_id
        rclpy.init(**kwargs)
        self.context = ctx
        self.executor = MultiThreadedExecutor(num_threads=self.num_threads, context=ctx)
        self._thread = threading.Thread(target=self._spin, name="ros2-executor", daemon=True)
        self._thread.start()
        return self

    def _spin(self) -> None:
        # A callback that raises must not stop the graph (every device would then time out):
        # log it and keep spinning until the context shuts down.
        ex = self.executor
        assert ex is not None
        while not self._stopping:
            try:
                ex.spin_once(timeout_sec=0.1)
            except (ExternalShutdownException, ShutdownException):
                break
            except Exception:
                if self._stopping or self.context is None or not self.context.ok():
                    break
                _log.exception("a ROS 2 callback raised; the graph keeps running")

    def create_node(self, name: str, **kwargs: Any) -> Node:
        """A node in this graph, spun by its executor."""
        self.start()
        node = Node(name, context=self.context, **kwargs)
        self.add_node(node)
        return node

    def add_node(self, node: Node) -> None:
        assert self.executor is not None, "start() the graph first"
        self._nodes.append(node)
        self.executor.add_node(node)

    def close(self) -> None:
        """Stop the executor, destroy the nodes, shut the context down. Idempotent."""
        if self.context is None:
            return
        self._stopping = True
        if self._thread is not None:
            self._thread.join(timeout=5.0)  # the spin loop ends within one 0.1 s wait
        ctx, self.context = self.context, None
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=2.0)
        for node in reversed(self._nodes):
            destroy_actions(node)
            with contextlib.suppress(Exception):  # best effort at shutdown
                node.destroy_node()
        self._nodes.clear()
        if ctx.ok():
            rclpy.shutdown(context=ctx)

    def __enter__(self) -> RosGraph:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def destroy_actions(node: Node) -> None:
    """Destroy the node's action servers and clients. ``Node.destroy_node`` leaves them (they
    are waitables), and each keeps the node, and so the context's DDS participant, alive until
    the garbage collector finds it: a closed graph then stays on the domain with a server that
    answers no goal, slowing discovery for every graph after it (and a client may send its goal
    to the dead server)."""
    from rclpy.action import ActionClient, ActionServer

    for w in list(node.waitables):
        if isinstance(w, ActionServer | ActionClient):
            with contextlib.suppress(Exception):  # best effort at shutdown
                w.destroy()


class Waiter:
    """Latest values guarded by one condition: callbacks ``update``, callers ``wait_for``."""

    def __init__(self) -> None:
        self.cond = threading.Condition()

    def notify(self) -> None:
        with self.cond:
            self.cond.notify_all()

    def wait_for(self, predicate: Callable[[], T | None], timeout_s: float, what: str) -> T:
        """Block until ``predicate()`` returns something other than None/False; raise
        TimeoutError naming ``what`` after ``timeout_s`` wall seconds."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while True:
                v = predicate()
                if v is not None and v is not False:
                    return v
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout_s:.1f} s waiting for {what}")
                self.cond.wait(min(left, 0.05))


def wait_future(future: Any, timeout_s: float, what: str) -> Any:
    """The result of an rclpy future that the executor thread completes."""
    done = threading.Event()
    future.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout_s):
        future.cancel()
        raise TimeoutError(f"timed out after {timeout_s:.1f} s waiting for {what}")
    exc = future.exception()
    if exc is not None:
        raise exc
    return future.result()


#: How often :func:`wait_discovered` looks (rclpy's own waits sleep 0.25 s between looks).
_DISCOVERY_POLL_S = 0.01


def wait_discovered(client: Any, timeout_s: float) -> bool:
    """Whether a service client's server (or an action client's) is discovered within
    ``timeout_s`` wall seconds. rclpy's ``wait_for_service`` / ``wait_for_server`` sleep a
    quarter second between looks (ros2/rclpy#58), which costs up to that per server on every
    connect; asking ``service_is_ready`` / ``server_is_ready`` every 10 ms does not."""
    is_ready = getattr(client, "service_is_ready", None) or client.server_is_ready
    deadline = time.monotonic() + timeout_s
    while not is_ready():
        if time.monotonic() >= deadline or not _context_ok(client):
            return bool(is_ready())
        time.sleep(_DISCOVERY_POLL_S)
    return True


def _context_ok(client: Any) -> bool:
    """Whether the client's context is still up (a closed graph discovers nothing more)."""
    ctx = getattr(client, "context", None) or getattr(
        getattr(client, "_node", None), "context", None
    )
    return ctx is None or bool(ctx.ok())
