"""copad_msgs_py.qos without a ROS graph: profiles are copied (rclpy writes overrides into the
profile it is given) and the incompatible-QoS text names the parameter that fixes it."""
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy

from copad_msgs_py.qos import _incompatible_text, copy_profile


class FakeNode:
    def resolve_topic_name(self, topic):
        return '/car1/' + topic


def test_copy_profile_is_equal_and_independent():
    shared = QoSProfile(depth=7, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
    c = copy_profile(shared)
    assert c == shared and c is not shared
    c.reliability = ReliabilityPolicy.BEST_EFFORT        # what an override does
    assert shared.reliability == ReliabilityPolicy.RELIABLE
    assert copy_profile(10).depth == 10


def test_incompatible_text_names_topic_policy_and_override():
    text = _incompatible_text(FakeNode(), 'subscription', 'v2x/map', QoSPolicyKind.DURABILITY)
    assert text.startswith('subscription /car1/v2x/map: a publisher with incompatible QoS '
                           '(durability)')
    assert text.endswith('qos_overrides./car1/v2x/map.subscription.durability')
    text = _incompatible_text(FakeNode(), 'publisher', 'v2x/predictions', QoSPolicyKind.DEADLINE)
    assert '(deadline)' in text and "the peer's QoS" in text and 'a subscription' in text
    assert '(invalid)' in _incompatible_text(FakeNode(), 'publisher', 't', 12345)
