"""What each object asks of a patient: its minimum holding force (`policy.holding`) on hands
from supple to spastic, measured once in simulation and shipped, so the app can say before a
grasp runs that the object lies beyond a patient's limits, or beyond what the glove can do
for that patient's hand.

A bisection takes about six episodes per object, too slow to run when a therapist presses
Preview, so `python -m policy.holding_table` measures every object on the nominal suite
(the device's limits) on each hand of `TABLE_MCP_STIFFNESS_NM_PER_RAD` and writes
`policy/data/min_holding_force.json`. The table records the scene's `sim.SIM_VERSION`;
`load` refuses a table of another version, so a change to the scene cannot leave a stale
table behind (regenerate it).

A hand is the default `PatientProfile` with its joint stiffnesses scaled to the MCP's, PIP
and DIP in proportion (as the robust suite draws them). A patient's hand is read as the
least stiff measured hand that is at least as stiff in every joint (`table_stiffness`), so a
need is never read off a hand more supple than the patient's, up to the stiffest measured
(MCP 0.64 N·m/rad, Modified Ashworth 3; a stiffer hand is read as that one, and the app says
so). Through its linkage the glove's 13 N per digit is a fraction of a newton-metre at the
finger's joints, so a stiff hand's springs take most of it: from MCP 0.15 N·m/rad on, no
object held in half of its episodes (README, "Evaluation suites").

The need is the median over the episodes that held at the device maximum, as a fraction of
each force-controlled actuator's device maximum (the probe holds every one at the same
fraction). An object is beyond a patient's limits when some actuator its grasp
force-controls is limited below that fraction of its maximum, and beyond the glove for a
hand on which fewer than half of the measured episodes held even at the device maximum (half
or more counts as held).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import statistics
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from glove.device import ACTUATORS
from glove.grasps import grasp_type
from sim import SIM_VERSION
from sim.model import PatientProfile
from sim.objects import OBJECT_NAMES, object_spec

TABLE_PATH = Path(__file__).resolve().parent / "data" / "min_holding_force.json"
TABLE_SEED = 9_000_000
"""Episode seeds of the shipped table (`policy.evaluate.episode_seed` from here): disjoint
from training (0-999,999), selection (1,000,000+) and the benches' fresh seeds (5,000,000+)."""
TABLE_EPISODES = 8
"""Nominal-suite episodes per object and hand of the shipped table."""
TABLE_MCP_STIFFNESS_NM_PER_RAD = (0.03, 0.045, 0.06, 0.08, 0.10, 0.15, 0.3, 0.64)
"""The hands of the shipped table, by MCP stiffness: the default hand (0.03, healthy or
flaccid) up to Modified Ashworth 3 (0.64), the robust suite's range; dense where the glove's
reach ends (README, "Evaluation suites")."""


class HoldingTableError(ValueError):
    """A table that is missing, malformed or of another scene version."""


STIFFNESS_TOLERANCE_NM_PER_RAD = 1e-12
"""A hand this close to a table hand's MCP stiffness is read as that hand (JSON round trip)."""


def table_hand(mcp_stiffness_nm_per_rad: float) -> PatientProfile:
    """The default hand with its joint stiffnesses scaled to this MCP's (PIP and DIP in
    proportion, damping unchanged), as the robust suite draws a hand."""
    _check_stiffness(mcp_stiffness_nm_per_rad)
    base = PatientProfile()
    k = mcp_stiffness_nm_per_rad / base.mcp_stiffness_nm_per_rad
    return PatientProfile(mcp_stiffness_nm_per_rad, base.pip_stiffness_nm_per_rad * k,
                          base.dip_stiffness_nm_per_rad * k, base.joint_damping_nms_per_rad)


def _check_stiffness(mcp_stiffness_nm_per_rad: float) -> None:
    """ValueError naming the field unless it is a finite number, 0 or above (not a bool)."""
    value = mcp_stiffness_nm_per_rad
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not math.isfinite(value) or value < 0:
        raise ValueError(f"mcp_stiffness_nm_per_rad: expected a finite number, 0 or above, "
                         f"got {value!r}")


def table_stiffness(hand: PatientProfile) -> float:
    """The MCP stiffness of the least stiff `table_hand` that is at least as stiff as `hand`
    in every finger joint: an identified hand's PIP or DIP may be stiffer, for its MCP, than
    the default hand's proportion."""
    hand.validate()
    base = PatientProfile()
    mcp = base.mcp_stiffness_nm_per_rad
    return max(hand.mcp_stiffness_nm_per_rad,
               hand.pip_stiffness_nm_per_rad * mcp / base.pip_stiffness_nm_per_rad,
               hand.dip_stiffness_nm_per_rad * mcp / base.dip_stiffness_nm_per_rad)


@dataclass(frozen=True)
class ObjectNeed:
    """One object's minimum holding force over the measured episodes of one hand."""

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

    @property
    def beyond_glove(self) -> bool:
        """Fewer than half of the episodes held even at the device maximum: on this hand the
        glove's full force does not hold the object, whatever the patient's limits."""
        return 2 * self.held_at_max < self.episodes


@dataclass(frozen=True)
class HandNeeds:
    """Every object's need on one measured hand."""

    mcp_stiffness_nm_per_rad: float
    needs: dict[str, ObjectNeed]


@dataclass(frozen=True)
class HoldingTable:
    sim_version: str
    seed: int
    episodes: int
    hands: tuple[HandNeeds, ...]
    """By MCP stiffness, ascending."""

    def hand_for(self, mcp_stiffness_nm_per_rad: float) -> HandNeeds:
        """The least stiff measured hand at or above this MCP stiffness (the stiffest for a
        stiffness above all)."""
        _check_stiffness(mcp_stiffness_nm_per_rad)
        for hand in self.hands:
            if hand.mcp_stiffness_nm_per_rad >= \
                    mcp_stiffness_nm_per_rad - STIFFNESS_TOLERANCE_NM_PER_RAD:
                return hand
        return self.hands[-1]

    def hand_of(self, hand: PatientProfile) -> HandNeeds:
        """The measured hand a patient's hand is read as (`table_stiffness`, `hand_for`)."""
        return self.hand_for(table_stiffness(hand))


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


@dataclass(frozen=True)
class GraspNeed:
    """What a grasp of one object asks of one patient, read from the table before it runs."""

    object_name: str
    patient_hand: PatientProfile
    read_stiffness_nm_per_rad: float
    """The patient's hand as a table hand's MCP stiffness (`table_stiffness`)."""
    hand: HandNeeds
    """The measured hand the patient's is read as (`HoldingTable.hand_of`)."""
    shortfalls: tuple[Shortfall, ...]
    """The patient's limits below the need (empty when the object is beyond the glove)."""
    held_on_supple_hand: bool
    """The glove's full force held it on the table's least stiff hand (so where it is beyond
    the glove, the hand's stiffness is why)."""

    @property
    def object_need(self) -> ObjectNeed:
        """The object's need on the measured hand."""
        return self.hand.needs[self.object_name]

    @property
    def beyond_glove(self) -> bool:
        """On the measured hand the glove's full force did not hold the object."""
        return self.object_need.beyond_glove

    @property
    def may_not_hold(self) -> bool:
        """Within the glove on the measured hand, but its full force did not hold the object
        in every measured grasp there."""
        n = self.object_need
        return not n.beyond_glove and n.held_at_max < n.episodes

    @property
    def stiffer_than_table(self) -> bool:
        """The patient's hand is stiffer than the stiffest measured one (read as that one)."""
        return (self.read_stiffness_nm_per_rad
                > self.hand.mcp_stiffness_nm_per_rad + STIFFNESS_TOLERANCE_NM_PER_RAD)


def measure(episodes: int = TABLE_EPISODES, seed: int = TABLE_SEED,
            hands_mcp_nm_per_rad: tuple[float, ...] = TABLE_MCP_STIFFNESS_NM_PER_RAD,
            objects: tuple[str, ...] = OBJECT_NAMES) -> HoldingTable:
    """Measure every object's need on the nominal suite, on each hand (minutes: about six
    episodes per object and episode where the glove holds it, one where it does not)."""
    from policy.evaluate import minimum_holding_forces
    from sim.env import GraspEnvCfg

    hands = []
    for mcp in sorted(hands_mcp_nm_per_rad):
        found = minimum_holding_forces(episodes, seed, objects,
                                       cfg=GraspEnvCfg(patient=table_hand(mcp)))
        needs = {}
        for obj, runs in found.items():
            held = [m.fraction for m in runs if m.fraction is not None]
            needs[obj] = ObjectNeed(obj, object_spec(obj).grasp,
                                    float(statistics.median(held)) if held else None,
                                    len(runs), len(held), tuple(m.fraction for m in runs))
        hands.append(HandNeeds(float(mcp), needs))
    return HoldingTable(SIM_VERSION, seed, episodes, tuple(hands))


def save(table: HoldingTable, path: Path = TABLE_PATH) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {"sim_version": table.sim_version, "seed": table.seed, "episodes": table.episodes,
            "hands": [{"mcp_stiffness_nm_per_rad": h.mcp_stiffness_nm_per_rad,
                       "needs": [asdict(n) for n in h.needs.values()]} for h in table.hands]}
    path.write_text(json.dumps(body, indent=1) + "\n")


def _load_hand(raw: dict[str, Any]) -> HandNeeds:
    needs = {n["object_name"]: ObjectNeed(**{**n, "fractions": tuple(n["fractions"])})
             for n in raw["needs"]}
    return HandNeeds(float(raw["mcp_stiffness_nm_per_rad"]), needs)


def load(path: Path = TABLE_PATH) -> HoldingTable:
    """The shipped table; HoldingTableError when it is missing, malformed or stale."""
    try:
        raw = json.loads(path.read_text())
        table = HoldingTable(str(raw["sim_version"]), int(raw["seed"]), int(raw["episodes"]),
                             tuple(_load_hand(h) for h in raw["hands"]))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise HoldingTableError(f"{path}: not a minimum-holding-force table ({exc})") from exc
    if table.sim_version != SIM_VERSION:
        raise HoldingTableError(f"{path}: measured on sim version {table.sim_version}, the "
                                f"scene is version {SIM_VERSION}: regenerate it with "
                                "`python -m policy.holding_table`")
    stiffness = [h.mcp_stiffness_nm_per_rad for h in table.hands]
    if not stiffness or not all(math.isfinite(k) and k > 0 for k in stiffness) \
            or any(a >= b for a, b in itertools.pairwise(stiffness)):
        raise HoldingTableError(f"{path}: hands must be by MCP stiffness, finite and above 0, "
                                f"ascending, got {stiffness}")
    for hand in table.hands:
        where = f"{path}: hand of MCP {hand.mcp_stiffness_nm_per_rad} N·m/rad"
        if missing := set(OBJECT_NAMES) - set(hand.needs):
            raise HoldingTableError(f"{where}: no entry for {', '.join(sorted(missing))}")
        for n in hand.needs.values():
            _check_need(n, where)
    return table


def _check_need(n: ObjectNeed, where: str) -> None:
    """HoldingTableError naming the object and field where an entry does not add up."""
    bad = f"{where}: {n.object_name}:"
    fractions = [f for f in n.fractions if f is not None]
    if any(isinstance(f, bool) or not isinstance(f, int | float) or not 0 < f <= 1
           for f in fractions):
        raise HoldingTableError(f"{bad} fractions must be None or in (0, 1], got "
                                f"{n.fractions}")
    if isinstance(n.episodes, bool) or n.episodes != len(n.fractions):
        raise HoldingTableError(f"{bad} episodes must count the fractions "
                                f"({len(n.fractions)}), got {n.episodes!r}")
    if isinstance(n.held_at_max, bool) or n.held_at_max != len(fractions):
        raise HoldingTableError(f"{bad} held_at_max must count the fractions that held "
                                f"({len(fractions)}), got {n.held_at_max!r}")
    median = float(statistics.median(fractions)) if fractions else None
    if n.fraction != median:
        raise HoldingTableError(f"{bad} fraction must be the median of the held fractions "
                                f"({median}), got {n.fraction!r}")


def shortfalls(need: ObjectNeed, patient_limits: tuple[float, ...],
               device_max: tuple[float, ...]) -> list[Shortfall]:
    """The force-controlled actuators whose patient limit lies below what the object needs
    (empty: within the limits, or beyond the glove, where no limit is the reason)."""
    if len(patient_limits) != len(ACTUATORS) or len(device_max) != len(ACTUATORS):
        raise ValueError(f"patient_limits and device_max need {len(ACTUATORS)} entries, got "
                         f"{len(patient_limits)} and {len(device_max)}")
    if need.fraction is None or need.beyond_glove:
        return []
    mask = grasp_type(need.grasp).force_mask
    return [Shortfall(need.object_name, a, need.fraction * m, lim)
            for a, on, lim, m in zip(ACTUATORS, mask, patient_limits, device_max, strict=True)
            if on and need.fraction * m > lim + 1e-9]


def assess(table: HoldingTable, obj: str, hand: PatientProfile,
           patient_limits: tuple[float, ...], device_max: tuple[float, ...]) -> GraspNeed:
    """What a grasp of `obj` asks of a patient with this hand (read as `table_stiffness`)
    and these force limits (N, N·m)."""
    read = table_stiffness(hand)
    measured = table.hand_for(read)
    if obj not in measured.needs:
        raise ValueError(f"object: expected one of {', '.join(OBJECT_NAMES)}, got {obj!r}")
    return GraspNeed(obj, hand, read, measured,
                     tuple(shortfalls(measured.needs[obj], patient_limits, device_max)),
                     not table.hands[0].needs[obj].beyond_glove)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Measure each object's minimum holding force "
                                 "on each hand and write the table the app ships.")
    ap.add_argument("--episodes", type=int, default=TABLE_EPISODES,
                    help=f"nominal-suite episodes per object and hand (default "
                    f"{TABLE_EPISODES})")
    ap.add_argument("--seed", type=int, default=TABLE_SEED)
    ap.add_argument("--out", type=Path, default=TABLE_PATH)
    args = ap.parse_args(argv)
    table = measure(args.episodes, args.seed)
    save(table, args.out)
    for hand in table.hands:
        print(f"hand of MCP {hand.mcp_stiffness_nm_per_rad:g} N·m/rad:")
        for n in hand.needs.values():
            frac = "none held" if n.fraction is None else f"{n.fraction:.3f}"
            beyond = ", beyond the glove" if n.beyond_glove else ""
            print(f"  {n.object_name:14s} {n.grasp:9s} {frac} ({n.held_at_max}/{n.episodes} "
                  f"held at the device maximum{beyond})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
