"""What each object asks of a patient's limits: its minimum holding force (`policy.holding`),
measured once in simulation and shipped, so the app can say before a grasp runs that the
object lies beyond a patient's limits.

A bisection takes about six episodes per object, too slow to run when a therapist presses
Preview, so `python -m policy.holding_table` measures every object on the nominal suite
(the default hand, the device's limits) and writes `policy/data/min_holding_force.json`.
The table records the scene's `sim.SIM_VERSION`; `load` refuses a table of another version,
so a change to the scene cannot leave a stale table behind (regenerate it).

The need is the median over the measured episodes, as a fraction of each force-controlled
actuator's device maximum (the probe holds every one at the same fraction). An object is
beyond a patient's limits when some actuator its grasp force-controls is limited below that
fraction of its maximum.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from glove.device import ACTUATORS
from glove.grasps import grasp_type
from sim import SIM_VERSION
from sim.objects import OBJECT_NAMES, object_spec

TABLE_PATH = Path(__file__).resolve().parent / "data" / "min_holding_force.json"
TABLE_SEED = 9_000_000
"""Episode seeds of the shipped table (`policy.evaluate.episode_seed` from here): disjoint
from training (0-999,999), selection (1,000,000+) and the benches' fresh seeds (5,000,000+)."""
TABLE_EPISODES = 8
"""Nominal-suite episodes per object of the shipped table."""


class HoldingTableError(ValueError):
    """A table that is missing, malformed or of another scene version."""


@dataclass(frozen=True)
class ObjectNeed:
    """One object's minimum holding force over the measured episodes."""

    object_name: str
    grasp: str
    fraction: float | None
    """Median over the episodes that held at the device maximum, as a fraction of each
    force-controlled actuator's maximum; None: none of them held even there."""
    episodes: int
    held_at_max: int
    """Episodes that held at the device maximum (the others are left out of the median)."""
    fractions: tuple[float | None, ...] = ()
    """Each episode's minimum holding fraction (None: not held at the maximum), in episode
    order, so that any one of them can be measured again."""


@dataclass(frozen=True)
class HoldingTable:
    sim_version: str
    seed: int
    episodes: int
    needs: dict[str, ObjectNeed]


@dataclass(frozen=True)
class Shortfall:
    """An actuator whose patient limit lies below what the object needs from it."""

    object_name: str
    actuator: str
    need: float
    """N (linear digits) or N·m (thumb CMC): the object's fraction of this actuator's
    device maximum."""
    limit: float
    """The patient's limit on that actuator, same unit."""


def measure(episodes: int = TABLE_EPISODES, seed: int = TABLE_SEED) -> HoldingTable:
    """Measure every object's need on the nominal suite (minutes: about six episodes per
    object and episode)."""
    from policy.evaluate import minimum_holding_forces

    found = minimum_holding_forces(episodes, seed)
    needs = {}
    for obj, runs in found.items():
        held = [m.fraction for m in runs if m.fraction is not None]
        needs[obj] = ObjectNeed(obj, object_spec(obj).grasp,
                                float(statistics.median(held)) if held else None,
                                len(runs), len(held), tuple(m.fraction for m in runs))
    return HoldingTable(SIM_VERSION, seed, episodes, needs)


def save(table: HoldingTable, path: Path = TABLE_PATH) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {**asdict(table), "needs": [asdict(n) for n in table.needs.values()]}
    path.write_text(json.dumps(body, indent=1) + "\n")


def load(path: Path = TABLE_PATH) -> HoldingTable:
    """The shipped table; HoldingTableError when it is missing, malformed or stale."""
    try:
        raw = json.loads(path.read_text())
        needs = {n["object_name"]: ObjectNeed(**{**n, "fractions": tuple(n["fractions"])})
                 for n in raw["needs"]}
        table = HoldingTable(str(raw["sim_version"]), int(raw["seed"]), int(raw["episodes"]),
                             needs)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise HoldingTableError(f"{path}: not a minimum-holding-force table ({exc})") from exc
    if table.sim_version != SIM_VERSION:
        raise HoldingTableError(f"{path}: measured on sim version {table.sim_version}, the "
                                f"scene is version {SIM_VERSION}: regenerate it with "
                                "`python -m policy.holding_table`")
    if missing := set(OBJECT_NAMES) - set(needs):
        raise HoldingTableError(f"{path}: no entry for {', '.join(sorted(missing))}")
    for n in needs.values():
        if n.fraction is not None and not 0 < n.fraction <= 1:
            raise HoldingTableError(f"{path}: {n.object_name}: fraction must be in (0, 1], "
                                    f"got {n.fraction}")
    return table


def shortfalls(table: HoldingTable, obj: str, patient_limits: tuple[float, ...],
               device_max: tuple[float, ...]) -> list[Shortfall]:
    """The force-controlled actuators whose patient limit lies below what `obj` needs
    (empty: within the limits, or no constant force held it even at the device maximum)."""
    if len(patient_limits) != len(ACTUATORS) or len(device_max) != len(ACTUATORS):
        raise ValueError(f"patient_limits and device_max need {len(ACTUATORS)} entries, got "
                         f"{len(patient_limits)} and {len(device_max)}")
    need = table.needs[obj]
    if need.fraction is None:
        return []
    mask = grasp_type(need.grasp).force_mask
    return [Shortfall(obj, a, need.fraction * m, lim)
            for a, on, lim, m in zip(ACTUATORS, mask, patient_limits, device_max, strict=True)
            if on and need.fraction * m > lim + 1e-9]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Measure each object's minimum holding force "
                                 "and write the table the app ships.")
    ap.add_argument("--episodes", type=int, default=TABLE_EPISODES,
                    help=f"nominal-suite episodes per object (default {TABLE_EPISODES})")
    ap.add_argument("--seed", type=int, default=TABLE_SEED)
    ap.add_argument("--out", type=Path, default=TABLE_PATH)
    args = ap.parse_args(argv)
    table = measure(args.episodes, args.seed)
    save(table, args.out)
    for n in table.needs.values():
        frac = "none held" if n.fraction is None else f"{n.fraction:.3f}"
        print(f"{n.object_name:14s} {n.grasp:9s} {frac} ({n.held_at_max}/{n.episodes} held "
              "at the device maximum)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
