"""``rads launch --nodes``: run a part of the stack's plan on this host, the rest on others.

The plan is made for the whole stack, then cut down to the named nodes, so every node keeps the
parameters it would have had: in particular the sequencer still waits for its command subscribers
(the driver, the recorder) to match before it starts, wherever on the network they run.  Nodes are
named by their short name (``driver``, ``model``, ``camera``, ``tracker``, ``sequencer``,
``recorder``, ``foxglove``) or their node name (``rads_driver``, ...).

Hosts find each other by DDS discovery (``--network``: multicast on the hosts' subnets; or a
Fast DDS discovery server, ``ROS_DISCOVERY_SERVER=HOST:PORT``, where multicast does not pass;
``rads discovery-server`` runs one).  Every host needs the same ``--domain-id``.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Sequence

NODE_PREFIX = "rads_"


def short_name(node_name: str) -> str:
    return node_name.removeprefix(NODE_PREFIX)


def parse_nodes(text: str) -> tuple[str, ...]:
    """'driver,model' -> ('driver', 'model'); the short names, in the given order, without repeats."""
    names = tuple(dict.fromkeys(short_name(part.strip()) for part in text.split(",") if part.strip()))
    if not names:
        raise ValueError(f"--nodes: no node named in {text!r} (e.g. --nodes driver or --nodes model,sequencer)")
    return names


def select_nodes(plan, names: Optional[Sequence[str]]):
    """The plan (a ``StackPlan``) with only the named nodes; all of it for ``names=None``.

    Raises ValueError naming a node the plan does not have, and the nodes it has."""
    if names is None:
        return plan
    planned = {short_name(spec.name): spec for spec in plan.specs}
    missing = [name for name in names if short_name(name) not in planned]
    if missing:
        raise ValueError(f"--nodes: {', '.join(missing)} not in this run's plan, which has "
                         f"{', '.join(planned)} (the driver needs --driver; the camera and tracker a scene with "
                         f"camera and ball sections; the recorder --record)")
    wanted = {short_name(name) for name in names}
    kept = [spec for spec in plan.specs if short_name(spec.name) in wanted]
    elsewhere = [short_name(spec.name) for spec in plan.specs if short_name(spec.name) not in wanted]
    notes = list(plan.notes)
    if elsewhere:
        notes.append(f"this host runs {', '.join(short_name(s.name) for s in kept)}; "
                     f"{', '.join(elsewhere)} are expected on other hosts")
    return dataclasses.replace(plan, specs=kept, notes=notes)
