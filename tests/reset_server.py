"""A stand-in for the sim's reset, over real DDS, for the tests of lost answers.

Fast DDS can drop a service's answer (the sim logs "failed to send response (timeout)"); the
drop cannot be forced on the real sim, so this node of the tests' own serves hsr/reset: it
announces the episode on hsr/episode as the sim does, then answers, holds the answer back (as
a dropped one looks to the client), or does neither (`behaviour`)."""

import threading

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import SingleThreadedExecutor
from rclpy.task import Future
from std_srvs.srv import Trigger

from dart_interface import names, qos
from dart_interface.status import EpisodeStatus, reset_message

__all__ = ["ResetServer"]


class ResetServer:
    """hsr/reset and hsr/episode on a context of their own; `behaviour` per request."""

    def __init__(self, domain: int):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("sim", context=self.context)
        self.episodes = self.node.create_publisher(DiagnosticStatus, names.EPISODE,
                                                   qos.LATCHED_QOS)  # fmt: skip
        # Reentrant: a held request's pending coroutine must not keep out the next one.
        self.node.create_service(Trigger, names.RESET, self._reset,
                                 callback_group=ReentrantCallbackGroup())  # fmt: skip
        self.behaviour, self.episode, self.requests = "answer", -1, 0
        self.answer = "answered"  # the answer's message; None: the sim's (episode K seed S)
        self.never = Future()  # what a held request waits for: its answer is never sent
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    async def _reset(self, request, response):
        self.requests += 1
        if self.behaviour in ("answer", "hold"):
            self.episode += 1
            status = EpisodeStatus(episode=self.episode, stamp=1, start_stamp=1,
                                   seed=100 + self.episode)  # fmt: skip
            self.episodes.publish(status.to_msg())
        if self.behaviour == "answer":
            message = self.answer or reset_message(self.episode, 100 + self.episode)
            response.success, response.message = True, message
            return response
        await self.never  # the client never sees an answer, as when Fast DDS drops it

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(5)
        self.node.destroy_node()
        self.context.try_shutdown()
