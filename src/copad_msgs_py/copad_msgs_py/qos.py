"""The suite's publishers and subscriptions: QoS a user can override from a params file, and
incompatible-QoS events reported instead of silently receiving nothing.

Every topic keeps the QoS chosen for it in its node (reliable, short queues, a latched map), and
takes ROS 2's own parameter overrides (``rclpy.qos_overriding_options``) for history, depth,
reliability and durability, e.g. for a peer tracker that publishes best effort::

    copad_fusion:
      ros__parameters:
        qos_overrides:
          /v2x/vehicle/tracks:
            subscription:
              reliability: best_effort

Why: a reliable subscription and a best-effort publisher (or a transient-local subscription and a
volatile publisher) never connect, and DDS only says so through an event. Each entity made here
passes that event to ``on_incompatible(text)`` (the node counts it, logs it and shows it in
/diagnostics) with the policy and the parameter that would fix it.
"""
from __future__ import annotations

from typing import Callable

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import QoSPolicyKind, QoSProfile
from rclpy.qos_overriding_options import QoSOverridingOptions

from copad_msgs_py.errors import StartupError

#: The policies a params file may override, for every topic of the suite.
OVERRIDABLE_POLICIES = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
                        QoSPolicyKind.DURABILITY)


def copy_profile(qos: QoSProfile | int) -> QoSProfile:
    """A fresh profile equal to ``qos`` (an int is a depth). rclpy writes overrides into the
    profile it is given, so a module-level constant shared by several topics must not be."""
    if isinstance(qos, int):
        return QoSProfile(depth=qos)
    return QoSProfile(history=qos.history, depth=qos.depth, reliability=qos.reliability,
                      durability=qos.durability, lifespan=qos.lifespan, deadline=qos.deadline,
                      liveliness=qos.liveliness,
                      liveliness_lease_duration=qos.liveliness_lease_duration)


def _incompatible_text(node, kind: str, topic: str, policy_kind) -> str:
    name = node.resolve_topic_name(topic)
    try:
        policy = QoSPolicyKind(int(policy_kind))
    except (TypeError, ValueError):
        policy = QoSPolicyKind.INVALID
    other = 'publisher' if kind == 'subscription' else 'subscription'
    fix = (f'qos_overrides.{name}.{kind}.{policy.name.lower()}' if policy in OVERRIDABLE_POLICIES
           else "the peer's QoS")
    return (f'{kind} {name}: a {other} with incompatible QoS ({policy.name.lower()}) is not '
            f'connected, no messages pass between them; match it with {fix}')


def _created(node, make, kind: str, topic: str):
    try:
        return make()
    except StartupError:
        raise
    except Exception as exc:  # noqa: BLE001 - rclpy raises several types for a bad override
        raise StartupError(f'QoS of {kind} {node.resolve_topic_name(topic)}: '
                           f'{type(exc).__name__}: {exc}') from None


def subscribe(node, msg_type, topic: str, callback, qos: QoSProfile | int, *,
              on_incompatible: Callable[[str], None], raw: bool = False):
    """``node.create_subscription`` with overridable QoS and the incompatible-QoS event."""
    def event(info):
        on_incompatible(_incompatible_text(node, 'subscription', topic, info.last_policy_kind))

    return _created(node, lambda: node.create_subscription(
        msg_type, topic, callback, copy_profile(qos), raw=raw,
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=event),
        qos_overriding_options=QoSOverridingOptions(OVERRIDABLE_POLICIES)),
        'subscription', topic)


def advertise(node, msg_type, topic: str, qos: QoSProfile | int, *,
              on_incompatible: Callable[[str], None]):
    """``node.create_publisher`` with overridable QoS and the incompatible-QoS event."""
    def event(info):
        on_incompatible(_incompatible_text(node, 'publisher', topic, info.last_policy_kind))

    return _created(node, lambda: node.create_publisher(
        msg_type, topic, copy_profile(qos),
        event_callbacks=PublisherEventCallbacks(incompatible_qos=event),
        qos_overriding_options=QoSOverridingOptions(OVERRIDABLE_POLICIES)),
        'publisher', topic)
