"""Which estimates the estimator publishes when it has fallen behind (plain Python, no rclpy).

The filter needs every encoder sample, in order, so a backed-up estimator still processes them all. But an
estimate computed from a sample that is already ``max_age_s`` old on the node clock is of no use to a
controller (it would act on the past, and a drive refuses commands that old) while publishing it costs
the estimator, the controller and the drive CPU at every hop of a graph that is already short of it. Such
estimates are therefore not published (counted ``skipped``); the filter state is unchanged, and the first
estimate of a sample that is recent again goes out as usual. A backlog thus drains at the cost of the
filter alone, instead of being passed down the graph, and the graph sheds load exactly when it is short.

The rule needs the encoder stamps on the node clock (a live graph on the wall clock; lock-step on
``/clock``, where the age is about 0 and nothing is ever skipped). Stamps on another clock (a bag's
recorded times, a test's stamps from 0) would make every estimate "old": so the rule engages only once a
sample of the current timeline has been seen within ``max_age_s`` of the node clock, either way
(``on_clock``). :meth:`PublishGate.reset` (a filter reset: time may have jumped onto another clock)
disengages it until the stamps show again that they are on the node clock: a stamp within ``max_age_s`` of
it, or one between the newest stamp ever seen there and the clock's now -- the same clock, behind (a flood
that resets the filter while the node is a second behind must not turn the rule off for as long as the node
stays behind; a bag's or a restarted simulation's stamps lie before that stamp). ``max_age_s = 0`` disables
it. Times are integer nanoseconds.
"""
import dataclasses

from rukf_ros.control.supervisor import MAX_ESTIMATE_AGE, EstimateAge

#: The estimator node's ``max_publish_age``: the controller's estimate-age rule and range, another name,
#: default and meaning.
MAX_PUBLISH_AGE = dataclasses.replace(
    MAX_ESTIMATE_AGE, name='max_publish_age', default=0.02,
    description='an estimate whose encoder sample is older than this on the node clock is not published '
    '(estimates_not_published); behind (a sample this old on arrival, or more input waiting than a 10 ms turn '
    'works off) the node takes its input as it comes, filters in turns of at most 10 ms (services and /diagnostics '
    'run between them) and sheds the waiting samples this much older than the node clock, or than the newest '
    'sample of a late live stream, all but the newest (samples_shed, a gap the filter predicts across); '
    '0 = publish every estimate, shed nothing by age')


class PublishGate:
    """``publish(stamp_ns, now_ns)``: whether the estimate of the sample stamped ``stamp_ns`` goes out at
    ``now_ns`` (node clock); counts ``skipped`` (module docstring). The age rule is the controller's
    (:class:`rukf_ros.control.supervisor.EstimateAge`), with ``max_publish_age`` (:data:`MAX_PUBLISH_AGE`)."""

    def __init__(self, max_age_s: float):
        self.on_clock = False
        self.clock_seen_ns: int | None = None     # the newest stamp seen within max_age of the node clock
        self.skipped = 0
        self.configure(max_age_s)

    def configure(self, max_age_s: float) -> None:
        """Take a new ``max_publish_age`` (s, 0 disables the rule)."""
        self.rule = EstimateAge(max_age_s, MAX_PUBLISH_AGE)

    def reset(self) -> None:
        """A new timeline (filter reset): its stamps must show again that they are on the node clock."""
        self.on_clock = False

    def observe(self, stamp_ns: int, now_ns: int) -> bool:
        """A sample stamped ``stamp_ns`` arrived at ``now_ns``: whether its stamp shows the node clock (then the
        rule engages). Looked at on arrival too, not only once estimated: a node behind from its first sample
        sees its stamps on the clock only there."""
        if not self.rule.on_clock(stamp_ns, now_ns):
            return False
        self.on_clock = True
        self.clock_seen_ns = stamp_ns if self.clock_seen_ns is None else max(self.clock_seen_ns, stamp_ns)
        return True

    def publish(self, stamp_ns: int, now_ns: int) -> bool:
        """Whether to publish the estimate stamped ``stamp_ns`` at ``now_ns`` (False: stale, counted in ``skipped``)."""
        if self.observe(stamp_ns, now_ns):
            return True
        if not self.on_clock and self.clock_seen_ns is not None and self.clock_seen_ns <= stamp_ns <= now_ns:
            self.on_clock = self.rule.max_age_ns > 0     # after a reset: the same clock, behind
        if self.on_clock and self.rule.stale(stamp_ns, now_ns):
            self.skipped += 1
            return False
        return True
