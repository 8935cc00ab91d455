"""``rukf-bag info BAG``: what a bag holds (files, duration, and per topic: type, count, rate, QoS).

The counts and rates come from reading every message, not only from metadata.yaml, so the command
also checks the bag: every record, chunk CRC, the footer and the summary section are validated (a
damaged one is a :class:`~rukf_ros.bag.errors.BagError`), and a count that disagrees with metadata.yaml
is reported as a problem (exit status 1): per topic, per file and for the whole bag.
"""
from dataclasses import dataclass, field

from rukf_ros.bag.reader import BagReader


@dataclass
class TopicSummary:
    name: str
    type: str
    count: int
    first: float          # log time, s
    last: float
    reliability: str
    durability: str
    depth: int

    @property
    def rate(self) -> float:
        """Messages per second over the topic's own span (0 for fewer than 2 messages)."""
        span = self.last - self.first
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass
class BagSummary:
    path: str
    files: list[str]
    size_bytes: int
    start: float
    end: float
    message_count: int
    topics: list[TopicSummary] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return max(0.0, self.end - self.start)

    def text(self) -> str:
        lines = [f'bag:        {self.path}',
                 f'files:      {", ".join(self.files)} ({self.size_bytes / 1e6:.2f} MB)',
                 f'duration:   {self.duration:.3f} s  (log time {self.start:.3f} .. {self.end:.3f} s)',
                 f'messages:   {self.message_count}',
                 f'topics:     {len(self.topics)}']
        width = max((len(t.name) for t in self.topics), default=5)
        type_width = max((len(t.type) for t in self.topics), default=4)
        lines.append(f'  {"topic":<{width}}  {"type":<{type_width}}  {"count":>8}  {"rate Hz":>9}  qos')
        for t in self.topics:
            lines.append(f'  {t.name:<{width}}  {t.type:<{type_width}}  {t.count:>8}  {t.rate:>9.2f}  '
                         f'{t.reliability}/{t.durability}/depth {t.depth}')
        lines += [f'problem: {p}' for p in self.problems]
        return '\n'.join(lines)


def summarize(bag_dir, progress=None) -> BagSummary:
    """Read the whole bag; ``progress(n)`` is called with the number of messages read so far."""
    reader = BagReader(bag_dir)
    counts: dict[str, int] = {t.name: 0 for t in reader.topics}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    total = 0
    per_file: list[int] = []
    for path in reader.files:
        before = total
        for topic, log_time, _ in reader.file_messages(path):
            counts[topic] += 1
            first.setdefault(topic, log_time)
            last[topic] = log_time
            total += 1
            if progress and total % 10000 == 0:
                progress(total)
        per_file.append(total - before)
    summary = BagSummary(path=str(reader.path), files=[p.name for p in reader.files],
                         size_bytes=sum(p.stat().st_size for p in reader.files),
                         start=min(first.values(), default=0) * 1e-9, end=max(last.values(), default=0) * 1e-9,
                         message_count=total)
    for record in reader.topics:
        qos = record.offered_qos_profiles[0] if record.offered_qos_profiles else {}
        summary.topics.append(TopicSummary(
            name=record.name, type=record.type, count=counts[record.name],
            first=first.get(record.name, 0) * 1e-9, last=last.get(record.name, 0) * 1e-9,
            reliability=str(qos.get('reliability', '?')), durability=str(qos.get('durability', '?')),
            depth=int(qos.get('depth', 0))))
        if counts[record.name] != record.message_count:
            summary.problems.append(f'{record.name}: {counts[record.name]} messages in the files, '
                                    f'{record.message_count} in metadata.yaml (`rukf-bag recover` rebuilds it)')
    for record, path, found in zip(reader.metadata.files, reader.files, per_file):
        if found != record.message_count:
            summary.problems.append(f'{path}: {found} messages in the file, {record.message_count} in '
                                    f'metadata.yaml (`rukf-bag recover` rebuilds it)')
    stated = reader.metadata.stated_message_count
    if stated is not None and stated != total:
        summary.problems.append(f'the bag: {total} messages in the files, {stated} in metadata.yaml '
                                f'(`rukf-bag recover` rebuilds it)')
    return summary
