"""A parameter the node does not have is named at start-up, with the closest known name."""
import pytest

pytestmark = pytest.mark.integration


def test_unknown_parameters_are_named_with_the_closest_known_one(ros_isolation):
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from copad_msgs_py.params import unknown_parameters, warn_unknown_parameters
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=ros_isolation.domain_id)
    node = Node('params_probe', context=ctx, parameter_overrides=[
        Parameter('num_thread', value=2), Parameter('publish_markers', value=False),
        Parameter('zzz', value=1)])
    try:
        node.declare_parameter('num_threads', 1)
        node.declare_parameter('publish_markers', True)
        assert unknown_parameters(node) == [('num_thread', 'num_threads'), ('zzz', '')]
        assert warn_unknown_parameters(node) == unknown_parameters(node)
        assert node.get_parameter('publish_markers').value is False     # known ones still apply
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
