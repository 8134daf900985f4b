"""The game and the simulated operator take the events executor when no sim-time timer paces them
(trigger:=pose, clock:=lockstep: they step on messages) and the classic one when one does."""
from __future__ import annotations

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from bihap_common.node_main import make_executor
from bihap_eval.game.game import GameNode
from bihap_eval.simulated_operator.simulated_operator import OperatorNode


@pytest.fixture
def ros():
    rclpy.init(args=[])
    yield
    rclpy.try_shutdown()


@pytest.mark.parametrize("cls,name,value,classic", [
    (GameNode, "trigger", "pose", False), (GameNode, "trigger", "timer", True),
    (OperatorNode, "clock", "lockstep", False), (OperatorNode, "clock", "realtime", True),
])
def test_sim_time_node_is_paced_only_with_a_sim_time_timer(ros, cls, name, value, classic) -> None:
    node = cls(parameter_overrides=[Parameter(name, value=value), Parameter("use_sim_time", value=True)])
    try:
        executor = make_executor("auto", node)
        assert isinstance(executor, SingleThreadedExecutor) is classic
        executor.shutdown()
    finally:
        node.destroy_node()
