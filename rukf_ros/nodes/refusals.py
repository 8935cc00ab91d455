"""Why an input stream is refused as a whole, in words a user can act on.

The estimator drops a malformed message and counts the reason (``empty``, ``unknown_joint``, ...). When every
message of a stream is refused -- the tracked joint is not in it, the effort its ``torque_source`` needs is
missing or NaN, it carries no position -- counts alone leave a new user guessing: :class:`RefusalTracker`
keeps the latest refusal and turns it into one sentence naming the topic (as resolved), the joint, the field
and the parameter to change; the node logs it (throttled) and puts it on ``/diagnostics``.
"""
from collections.abc import Sequence

from rukf_ros.nodes.joint_state import BadMessage

#: Messages refused in a row after which the stream counts as refused as a whole.
REFUSED_IN_ROW = 20
#: Least time between two log lines about a refused stream (s).
LOG_PERIOD = 10.0


class RefusalTracker:
    """Refusals in a row on one topic and the sentence that explains the latest one."""

    def __init__(self, topic: str, joint: str, torque_source: str):
        self.topic, self.joint, self.torque_source = topic, joint, torque_source
        self.in_row = 0
        self.latest: BadMessage | None = None
        self.names: Sequence[str] = ()

    def refused(self, bad: BadMessage, names: Sequence[str] = ()) -> None:
        self.in_row += 1
        self.latest, self.names = bad, tuple(names)

    def accepted(self) -> None:
        self.in_row = 0

    @property
    def whole_stream(self) -> bool:
        """Whether the last REFUSED_IN_ROW messages were all refused."""
        return self.in_row >= REFUSED_IN_ROW

    def explanation(self) -> str:
        """``<topic>: every message refused (<n> in a row): <what is wrong>; <what to change>``."""
        return f'{self.topic}: every message refused ({self.in_row} in a row): {self._cause()}'

    def _cause(self) -> str:
        bad, joint = self.latest, self.joint
        if bad is None:
            return 'no message yet'
        if bad.reason == 'unknown_joint':
            names = ', '.join(self.names[:8]) + (', ...' if len(self.names) > 8 else '')
            return f'joint {joint!r} is not in the messages (they name {names}); set joint_name'
        if bad.field == 'effort' and bad.reason in ('empty', 'non_finite'):
            what = 'no effort' if bad.reason == 'empty' else f'effort {bad.detail.split("= ")[-1]}'
            return (f'the messages carry {what} for joint {joint!r} and torque_source is {self.torque_source!r}; '
                    'set torque_source to auto (effort when reported, else the torque command topic) or command')
        if bad.field == 'position' and bad.reason in ('empty', 'non_finite'):
            what = 'no position' if bad.reason == 'empty' else f'position {bad.detail.split("= ")[-1]}'
            return (f'the messages carry {what} for joint {joint!r}: the estimator needs its angle; remap the '
                    'encoder topic to one that has it, or set joint_name')
        if bad.reason == 'mismatched_arrays':
            return f'{bad.detail} (every array must hold one value per joint name, or none)'
        return f'{bad.reason}' + (f' ({bad.detail})' if bad.detail else '') + f' for joint {joint!r}'
