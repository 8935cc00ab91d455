"""The process statistics line every node prints on clean shutdown (docs/architecture.md).

    RUKF_STATS {"node": "<name>", "published": {"<topic>": n}, "received": {"<topic>": n},
                "dropped": {"<topic>:<reason>": n}, ...}

Further keys may follow (e.g. motor_sim's ``truth``); parsers must ignore what they do not know.
"""
import json
from collections import Counter
from dataclasses import dataclass, field

STATS_PREFIX = 'RUKF_STATS '


@dataclass
class MessageCounters:
    """Per-topic message counts of one node: what it published, received and dropped (with why)."""

    published: Counter = field(default_factory=Counter)
    received: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)

    def drop(self, topic: str, reason: str) -> None:
        self.dropped[f'{topic}:{reason}'] += 1

    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def as_dict(self, node: str, **extra) -> dict:
        return {'node': node, 'published': dict(self.published), 'received': dict(self.received),
                'dropped': dict(self.dropped), **extra}


def format_stats_line(stats: dict) -> str:
    """One line, no newline inside: the prefix and compact JSON."""
    return STATS_PREFIX + json.dumps(stats, separators=(',', ':'), sort_keys=True)


def parse_stats_line(line: str):
    """The stats dict of a ``RUKF_STATS`` line, or None if the line is something else."""
    line = line.strip()
    if not line.startswith(STATS_PREFIX):
        return None
    try:
        stats = json.loads(line[len(STATS_PREFIX):])
    except json.JSONDecodeError:
        return None
    return stats if isinstance(stats, dict) and 'node' in stats else None


def find_stats(text: str):
    """The last stats dict in a process's stdout, or None."""
    found = None
    for line in text.splitlines():
        stats = parse_stats_line(line)
        if stats is not None:
            found = stats
    return found
