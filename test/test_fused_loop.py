"""fused_loop's hand-over (rukf_ros.nodes.fused_loop) on stand-in nodes: what one member publishes on a topic another
subscribes reaches that subscriber's own callback with the very bytes published, after the publishing callback has
returned and in publication order, still published for observers; the subscription is removed (nothing twice);
other topics are left alone; the executor is served after every delivered chain. The whole layout against separate
processes, byte for byte: test_composition."""
from rukf_ros.cdr import encode_clock
from rukf_ros.nodes.fused_loop import FusedExecutor, InProcessLinks


class _Publisher:
    def __init__(self, topic):
        self.topic_name = topic
        self.sent = []

    def publish(self, data):
        self.sent.append(data)


class _Subscription:
    def __init__(self, topic, callback):
        self.topic_name = topic
        self.callback = callback


class _Clock:
    def __init__(self):
        self.times = []

    def set_ros_time_override(self, time):
        self.times.append(time.nanoseconds)


class _Node:
    def __init__(self, publishes=(), subscribes=()):
        self.publishers = [_Publisher(topic) for topic in publishes]
        self.subscriptions = [_Subscription(topic, callback) for topic, callback in subscribes]
        self.clock = _Clock()

    def destroy_subscription(self, subscription):
        self.subscriptions.remove(subscription)

    def get_clock(self):
        return self.clock


class _Executor:
    def __init__(self):
        self.spins = []

    def spin_once(self, timeout_sec=None):
        self.spins.append(timeout_sec)


def test_a_sample_is_handed_on_after_its_callback_in_order_and_still_published():
    calls = []
    drive = _Node(publishes=['/encoder', '/clock', '/truth'],
                  subscribes=[('/command', lambda d: calls.append(('drive', d)))])
    estimator = _Node(publishes=['/estimate'], subscribes=[('/encoder', None), ('/clock', None),
                                                           ('/outside', lambda d: calls.append(('outside', d)))])
    controller = _Node(publishes=['/command'], subscribes=[('/estimate', None)])

    def on_encoder(data):
        calls.append(('estimator', data))
        estimator.publishers[0].publish(b'estimate ' + data)
        calls.append(('estimator returned', data))

    def on_estimate(data):
        calls.append(('controller', data))
        controller.publishers[0].publish(b'command')
    estimator.subscriptions[0].callback = on_encoder
    controller.subscriptions[0].callback = on_estimate
    encoder, clock, truth = drive.publishers
    links = InProcessLinks([drive, estimator, controller])
    executor = FusedExecutor(_Executor(), links)

    assert sorted(links.fused_topics) == ['/command', '/encoder', '/estimate']
    # Removed where handed over (encoder, estimate, command, the clock's time source); the rest stays.
    assert drive.subscriptions == [] and controller.subscriptions == []
    assert [s.topic_name for s in estimator.subscriptions] == ['/outside']
    clock.publish(encode_clock(7_000_000))
    encoder.publish(b'k1')
    encoder.publish(b'k2')
    truth.publish(b'theta')
    assert calls == []                  # nothing runs inside the publisher's call
    executor.spin_once(timeout_sec=5.0)
    assert calls == [('estimator', b'k1'), ('estimator returned', b'k1'), ('estimator', b'k2'),
                     ('estimator returned', b'k2'), ('controller', b'estimate k1'), ('controller', b'estimate k2'),
                     ('drive', b'command'), ('drive', b'command')]
    assert executor.executor.spins == [0.0]          # served once, without waiting, after the chain
    # Observers get everything, unchanged.
    assert encoder.sent == [b'k1', b'k2'] and truth.sent == [b'theta'] and clock.sent == [encode_clock(7_000_000)]
    assert estimator.publishers[0].sent == [b'estimate k1', b'estimate k2']
    assert controller.publishers[0].sent == [b'command', b'command']
    assert estimator.clock.times == [7_000_000] and drive.clock.times == []
    executor.spin_once(timeout_sec=5.0)                # nothing queued: the executor's own wait
    assert executor.executor.spins == [0.0, 5.0] and links.delivered == 6


class _RosClock(_Clock):
    def __init__(self):
        super().__init__()
        self.active = False

    def _set_ros_time_is_active(self, enabled):
        self.active = enabled


def test_on_wall_time_the_members_after_the_drive_keep_the_time_of_its_newest_sample():
    # No /clock in the process: the estimator's and the controller's clocks are set from each encoder sample's
    # stamp as it is published (before its hand-over runs), the drive's own clock is left alone.
    from rukf_ros.cdr.joint_state import encode
    from rukf_ros.nodes import topics

    drive = _Node(publishes=[topics.ENCODER], subscribes=[(topics.TORQUE_COMMAND, lambda d: None)])
    estimator = _Node(publishes=[topics.STATE_ESTIMATE], subscribes=[(topics.ENCODER, None)])
    controller = _Node(publishes=[topics.TORQUE_COMMAND], subscribes=[(topics.STATE_ESTIMATE, lambda d: None)])
    for node in (drive, estimator, controller):
        node.clock = _RosClock()
    seen = []
    estimator.subscriptions[0].callback = lambda data: seen.append(list(estimator.clock.times))
    links = InProcessLinks([drive, estimator, controller])
    assert estimator.clock.active and controller.clock.active and not drive.clock.active
    first, second = 1_798_000_000_123_000_000, 1_798_000_000_124_000_000
    drive.publishers[0].publish(encode(first, ['motor'], [0.1], [0.0], [0.0]))
    drive.publishers[0].publish(encode(second, ['motor'], [0.2], [0.0], [0.0]))
    links.deliver()
    assert estimator.clock.times == controller.clock.times == [first, second] and drive.clock.times == []
    assert seen == [[first, second], [first, second]]     # set at publication, before the hand-over
