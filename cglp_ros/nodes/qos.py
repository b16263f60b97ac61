# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
QoS a params file can override, on every publisher and subscription of the nodes.

Each endpoint is created with rclpy's ``QoSOverridingOptions``, so it declares
the read-only parameters ``qos_overrides.<topic>.<publisher|subscription>.<policy>``
(REP 2003 style; ``<topic>`` fully qualified, e.g. ``/axis1/cglp/encoder``) for
the policies in :data:`OVERRIDABLE`.  A hardware driver that publishes the
encoder best effort, as drivers publishing with ``qos_profile_sensor_data``
do, matches the controller once its params file says::

    controller:
      ros__parameters:
        qos_overrides:
          /cglp/encoder:
            subscription:
              reliability: best_effort

A lockstep loop needs every message (a lost one stalls the loop until a
resend), so its loop topics refuse ``best_effort`` with the reason; realtime
mode accepts it, and the sample loop counts every sample that did not arrive.
A value rclpy does not know, or of the wrong type, is refused at creation in
one line that names the parameter.
"""
from __future__ import annotations

from cglp_core.errors import ParameterError

__all__ = ['OVERRIDABLE_POLICIES', 'create_publisher', 'create_subscription',
           'declare_overrides', 'only_overrides', 'override_name']

#: The policies with a ``qos_overrides`` parameter on every endpoint.
OVERRIDABLE_POLICIES = ('history', 'depth', 'reliability', 'durability')


def only_overrides(parameters) -> bool:
    """
    Tell whether a parameter set holds ``qos_overrides`` only.

    rclpy declares them when an endpoint is created, and a declaration runs the
    node's set-parameters callbacks (which may be half set up by then); they
    are read-only afterwards, so a callback has nothing to check in them.
    """
    return all(p.name.startswith('qos_overrides.') for p in parameters)


def override_name(node, topic: str, kind: str, policy: str) -> str:
    """Return the parameter name of ``policy`` for the ``kind`` endpoint of ``topic``."""
    return f'qos_overrides.{node.resolve_topic_name(topic)}.{kind}.{policy}'


def _options(node, topic: str, kind: str, lossless: bool):
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.qos import QoSPolicyKind, QoSReliabilityPolicy
    from rclpy.qos_overriding_options import QoSOverridingOptions

    def check(qos) -> SetParametersResult:
        if lossless and qos.reliability == QoSReliabilityPolicy.BEST_EFFORT:
            return SetParametersResult(successful=False, reason=(
                f'{override_name(node, topic, kind, "reliability")}: best_effort is refused '
                'in lockstep mode: a lockstep loop needs every message (a lost one stalls it '
                'until a resend); use reliable, or mode realtime, which counts what is lost'))
        return SetParametersResult(successful=True)
    return QoSOverridingOptions([QoSPolicyKind[p.upper()] for p in OVERRIDABLE_POLICIES],
                                callback=check)


def _created(node, topic: str, kind: str, make):
    """Run ``make()``; turn rclpy's override errors into one line naming the parameter."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.qos_overriding_options import InvalidQosOverridesError
    try:
        return make()
    except InvalidQosOverridesError as exc:
        # rclpy puts its own words before the reason; the reason names the parameter
        raise ParameterError(str(exc).split('are not valid: ', 1)[-1]) from None
    except RuntimeError as exc:
        # rclpy: "Unexpected QoS override for policy `reliability`: `sometimes`"
        text = str(exc)
        if not text.startswith('Unexpected QoS override'):
            raise
        policy = text.split('`')[1] if text.count('`') >= 2 else '?'
        value = text.split('`')[3] if text.count('`') >= 4 else '?'
        raise ParameterError(
            f'{override_name(node, topic, kind, policy)}: {value!r} is not a {policy} '
            f'rclpy knows ({_choices(policy)})') from None
    except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
        name = getattr(exc, 'parameter', None)
        name = getattr(name, 'name', None) or f'qos_overrides.{node.resolve_topic_name(topic)}'
        raise ParameterError(f'{name}: {" ".join(str(exc).split())}') from None


def _choices(policy: str) -> str:
    import rclpy.qos
    enum = getattr(rclpy.qos, f'{policy.capitalize()}Policy', None)
    if enum is None:
        return 'a number of nanoseconds' if policy != 'depth' else 'an integer'
    return ', '.join(m.name.lower() for m in enum if m.name != 'UNKNOWN')


def _own(qos):
    """Return a copy of a profile (or a depth): rclpy applies the overrides in place."""
    import copy

    from rclpy.qos import QoSProfile
    return QoSProfile(depth=qos) if isinstance(qos, int) else copy.copy(qos)


def create_publisher(node, msg_type, topic: str, qos, *, lossless: bool = False, **kwargs):
    """
    ``node.create_publisher`` with ``qos_overrides`` parameters (module notes).

    ``qos``: a profile or a depth, as rclpy takes it; the profile is copied
    (rclpy writes the overrides into it, and the nodes share one profile
    between topics).  ``lossless``: refuse a best-effort override (a lockstep
    loop topic).
    """
    profile = _own(qos)
    return _created(node, topic, 'publisher', lambda: node.create_publisher(
        msg_type, topic, profile, qos_overriding_options=_options(node, topic, 'publisher',
                                                                  lossless), **kwargs))


def create_subscription(node, msg_type, topic: str, callback, qos, *, lossless: bool = False,
                        **kwargs):
    """``node.create_subscription`` with ``qos_overrides`` parameters (see create_publisher)."""
    profile = _own(qos)
    return _created(node, topic, 'subscription', lambda: node.create_subscription(
        msg_type, topic, callback, profile,
        qos_overriding_options=_options(node, topic, 'subscription', lossless), **kwargs))


def declare_overrides(node, topic: str, qos, *, lossless: bool = False):
    """
    Apply the ``qos_overrides`` of a subscription that rclpy's API does not create.

    The recorder takes its messages through rcl subscriptions of its own
    (a reader thread, not the executor); this declares and applies the same
    parameters ``create_subscription`` would, and returns the profile.
    """
    from rclpy.qos_overriding_options import _declare_qos_parameters
    from rclpy.subscription import Subscription
    profile = _own(qos)
    # rclpy's own routine (what Node.create_subscription calls): the same names, the
    # same checks, the same read-only descriptors
    _created(node, topic, 'subscription', lambda: _declare_qos_parameters(
        Subscription, node, node.resolve_topic_name(topic), profile,
        _options(node, topic, 'subscription', lossless)))
    return profile
