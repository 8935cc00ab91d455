"""The drive's command rules: which torque a motor drive applies over the next sample (plain Python, no rclpy).

A real drive never applies a command it cannot trust. :class:`CommandHold` keeps the newest torque command
by stamp (the stamp says which sample the command answers) and decides, at each sample, what is applied:

* a command stamped before the newest one accepted is **stale**: ignored and counted (``stale_commands``),
  so a queue that delivers old commands late cannot move the motor backwards in time;
* a command stamped like the newest one replaces it (the later word on the same sample wins);
* a command stamped more than ``max_age_ns`` after the drive's newest sample (before the first sample: after
  the drive's start) answers a sample that does not exist (a stray stamp, a sender on another clock): refused
  and counted (``future_commands``), so one stray stamp in 2038 cannot make every real command look stale,
  not even one that arrives before the first sample;
* when the newest command answers a sample more than ``max_age_ns`` before the sample about to be applied
  (the drive's own time, its sample stamps), the command has **timed out**: until a command recent enough
  arrives the drive brakes, ``-brake_damping * velocity`` on its own velocity measurement (a drive's quick
  stop: the motor is brought to rest instead of coasting on, which at speed would carry it far past where
  the controller last wanted it), or applies zero torque with ``brake_damping = 0`` (``timed_out_samples``
  counts the samples, ``timeouts`` the times it entered the timeout). Before the first command the age is
  counted from the drive's start.
  ``max_age_ns = 0`` turns all of this off: the command received last is applied, whatever its stamp.

In lock-step the drive waits for each sample's own command, so the newest command is never older than the
sample and nothing here changes what is applied. Times are integer nanoseconds of the drive's clock.
"""
import math

from rukf_ros.settings import Setting

#: :class:`CommandHold`'s ``brake_damping`` (motor_sim's parameter of the name): declared here, checked there.
BRAKE_DAMPING = Setting('timeout_brake_damping', 1.0, 'while the command has timed out (max_command_age): brake with '
                        'this times the encoder velocity (clamped to max_torque), so the motor comes to rest instead '
                        'of coasting on; 0 = zero torque', unit='N m s/rad', minimum=0.0, maximum=1e3, runtime=True)

class CommandHold:
    """The newest torque command by stamp, and the torque it yields at a sample (module docstring).

    Args:
        max_age_ns: largest ``sample stamp - command stamp`` (ns) at which the command is still applied;
            0 disables the timeout.
        start_ns: the drive's first sample stamp: before any command, the age is counted from it.
        brake_damping: N m s/rad of the brake while timed out (0: zero torque; :data:`BRAKE_DAMPING`).
    """

    def __init__(self, max_age_ns: int, start_ns: int = 0, brake_damping: float = 0.0):
        self.max_age_ns = 0
        self.brake_damping = 0.0
        self.configure(max_age_ns, brake_damping)
        self.start_ns = int(start_ns)
        self.torque = 0.0                       # the newest accepted command
        self.stamp_ns: int | None = None     # its stamp
        self.stale_commands = 0
        self.future_commands = 0
        self.timeouts = 0
        self.timed_out_samples = 0
        self.timed_out = False                  # whether the last sample applied ran on a timed-out command

    def configure(self, max_age_ns: int, brake_damping: float | None = None) -> None:
        """Set the command timeout (ns, 0 disables it) and, when given, the brake damping (N m s/rad)."""
        if isinstance(max_age_ns, bool) or not isinstance(max_age_ns, int) or max_age_ns < 0:
            raise ValueError(f'max_age_ns must be an integer >= 0, got {max_age_ns!r}')
        if brake_damping is not None:
            BRAKE_DAMPING.validate(brake_damping)
            self.brake_damping = float(brake_damping)
        self.max_age_ns = max_age_ns

    def offer(self, stamp_ns: int, torque: float, sample_ns: int | None = None) -> bool:
        """A command arrived while ``sample_ns`` is the drive's newest sample (None before the first):
        True if it is now the one in force, False if it was stale or stamped in the future (counted).
        Before the first sample the drive's start stands in for its newest sample."""
        if not math.isfinite(torque):
            raise ValueError(f'torque must be finite, got {torque!r}')
        if self.max_age_ns > 0:
            newest = self.start_ns if sample_ns is None else sample_ns
            if stamp_ns - newest > self.max_age_ns:
                self.future_commands += 1
                return False
            if self.stamp_ns is not None and stamp_ns < self.stamp_ns:
                self.stale_commands += 1
                return False
        self.torque, self.stamp_ns = float(torque), int(stamp_ns)
        return True

    def age_ns(self, sample_ns: int) -> int:
        """How long before ``sample_ns`` the command in force was stamped (before any: the drive's start)."""
        return sample_ns - (self.start_ns if self.stamp_ns is None else self.stamp_ns)

    def apply(self, sample_ns: int, velocity: float = 0.0) -> tuple[float, bool]:
        """The torque to apply from the sample stamped ``sample_ns`` on, and whether the command timed out
        (then the torque is the brake's on ``velocity``, rad/s, the drive's own measurement; 0.0 without a
        brake). Call once per sample: it counts."""
        timed_out = self.max_age_ns > 0 and self.age_ns(sample_ns) > self.max_age_ns
        if timed_out:
            self.timed_out_samples += 1
            self.timeouts += int(not self.timed_out)
        self.timed_out = timed_out
        if not timed_out:
            return self.torque, False
        return (-self.brake_damping * velocity if self.brake_damping and math.isfinite(velocity) else 0.0), True
