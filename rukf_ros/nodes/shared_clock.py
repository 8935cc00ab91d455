"""One clock for the nodes of one process: the rule a container applies before it builds its nodes.

Stamps from one clock compared with another's are meaningless (motor_sim's simulated time against wall time:
every estimate looks 1.8e9 s old), so composed nodes never mix them:

* With a node that drives the clock (motor_sim: ``publish_clock`` true = simulated time, false = its wall
  clock), every other node runs on that clock: ``use_sim_time`` follows it unless given.
* Without one, a ``use_sim_time`` given to some nodes (``-p rukf_estimator:use_sim_time:=true``) is the
  clock of all of them.
* A ``use_sim_time`` given explicitly that contradicts the clock (or another node's) is refused, in one line
  naming ``use_sim_time``, before anything runs.

Pure: :func:`plan_clock` takes what was given and returns what each node must be told, or why not.
"""

USE_SIM_TIME = 'use_sim_time'


def _clock_name(sim_time: bool) -> str:
    return 'simulated time' if sim_time else 'wall time'


def plan_clock(driver: tuple[str, bool, bool | None] | None,
               given: dict[str, bool | None]) -> tuple[dict[str, bool], str | None]:
    """The ``use_sim_time`` each node must be built with, or the reason the combination is refused.

    ``driver``: ``(name, stamps_sim_time, its own use_sim_time if given)`` of the node whose stamps are the
    process's time (motor_sim), or None. ``given``: the other nodes' ``use_sim_time`` as given on the command
    line or in a parameter file (None: not given). Returns ``({node: use_sim_time}, None)`` for the nodes that
    must be told (the others already agree) or ``({}, reason)``.
    """
    if driver is not None:
        name, sim_time, own = driver
        if own and not sim_time:
            return {}, (f"{name}: {USE_SIM_TIME}:=true, but {name} stamps with wall time (publish_clock false) and "
                        f"nothing publishes /clock; drop {USE_SIM_TIME} or set {name}:publish_clock:=true")
        reason = f"{name} stamps with {_clock_name(sim_time)} (publish_clock {'true' if sim_time else 'false'})"
        fix = f'drop it or set {name}:publish_clock:={"false" if sim_time else "true"}'
    else:
        explicit = {node: value for node, value in given.items() if value is not None}
        if len(set(explicit.values())) > 1:
            listed = ', '.join(f'{node} {str(value).lower()}' for node, value in sorted(explicit.items()))
            return {}, (f'{USE_SIM_TIME} differs between the nodes of one process ({listed}): give it once '
                        f'for all (-p {USE_SIM_TIME}:=...)')
        if not explicit:
            return {}, None
        sim_time = next(iter(explicit.values()))
        reason, fix = f'another node of this process runs on {_clock_name(sim_time)}', 'give it once for all'
    for node, value in sorted(given.items()):
        if value is not None and value != sim_time:
            return {}, (f'{node}: {USE_SIM_TIME}:={str(value).lower()} contradicts the clock of this process '
                        f'({reason}); {fix}')
    return {node: sim_time for node, value in given.items() if value is None}, None
