"""What the learner must find for every task style, read from the paper (§VI, Tables I and II, Fig. 1).

``expected(task, n_demos=6) -> dict`` with keys

- ``edges``: set of (slave, master) HMSR pairs the paper shows (object-object and object-virtual pairs;
  grasps are separate) — the learner must find them;
- ``optional_edges``: pairs our synthetic data may legitimately add although the paper's figure does not
  draw them (e.g. a p2P to the virtual plate, since our plates always stay on the table);
- ``not_edges``: pairs that must be absent: the reverse of a master-slave pair the paper shows (the DAG's
  direction), a static object as a slave, and truncations the paper reports that our data reproduces (no
  constraint of any kind holds for them in our demos);
- ``truncated_in_paper``: pairs the paper reports truncated but where our noise-free synthetic data keeps a
  salient constraint — typically a p2P to the table plane, since every object ends lying on the table (e.g.
  spoon → banana in Pl_sp,ba). A learner may keep them; tests should not require their absence;
- ``grasps``: set of (hand, object);
- ``strategy``: uncoordinated_unimanual | uncoordinated_bimanual | loosely_coupled | tightly_coupled_symmetric;
- ``dominant``: the dominant hand (the one whose group holds the slave object) or None;
- ``constraints``: {(slave, master): set of types} — only the types the paper states
  (p2p, p2l, p2P, p2c, p2S, pose);
- ``not_constraints``: {(slave, master): set of types} the paper says were eliminated;
- ``static``: objects that never move (top-level masters); ``source``: where in the paper this comes from.

Names: objects by their name in the scene (cup, kettle, glass, beer_bottle, spoon, plate, serving_tray,
tablemat, cutboard, pan, potmat, banana, sponge), virtual objects ``virtual_<object>``, hands ``left_hand``
and ``right_hand``.
"""
from __future__ import annotations

import copy

from .world import TASKS

STRATEGIES = ("uncoordinated_unimanual", "uncoordinated_bimanual", "loosely_coupled", "tightly_coupled_symmetric")
CONSTRAINT_TYPES = ("p2p", "p2l", "p2P", "p2c", "p2S", "pose")


def v(name: str) -> str:
    """The virtual object (initial state) of a moving object."""
    return f"virtual_{name}"


def _spec(edges, grasps, strategy, dominant, constraints, not_edges=(), optional=(), not_constraints=None,
          static=(), source="", truncated=()):
    return {"edges": set(edges), "optional_edges": set(optional), "not_edges": set(not_edges),
            "truncated_in_paper": set(truncated),
            "grasps": set(grasps), "strategy": strategy, "dominant": dominant,
            "constraints": {k: set(t) for k, t in constraints.items()},
            "not_constraints": {k: set(t) for k, t in (not_constraints or {}).items()},
            "static": set(static), "source": source}


# ---- Place spoon (Table I). Left hand grasps the spoon, right hand the plate in every bimanual style.
# "For all bimanual Pl_sp tasks, Bi-KVIL extracts a loosely-coupled bimanual coordination strategy with the
# right hand group being non-dominant since the plate is a master of the spoon" -> dominant = left hand.
# The plate is the spoon's master in every bimanual style (the paper's Table I: never spoon over plate),
# so (plate, spoon) must be absent.
_SP_GRASPS = {("left_hand", "spoon"), ("right_hand", "plate")}
_SP_NOT = {("plate", "spoon")}


def _place_spoon(style: int, n: int) -> dict:
    S, P, VS, VP = "spoon", "plate", v("spoon"), v("plate")
    src = f"Table I, Pl^{style}_sp with {n} demos; §VI-A"
    if style == 1:
        if n <= 3:
            # Pl^1(3): plate -> virtual spoon 2×p2p; spoon -> plate p2p; spoon -> virtual spoon p2p
            c = {(P, VS): {"p2p"}, (S, P): {"p2p"}, (S, VS): {"p2p"}}
        elif n == 4:
            # Pl^1(4): as (3) plus 2×p2l of the spoon to the virtual spoon
            c = {(P, VS): {"p2p"}, (S, P): {"p2p"}, (S, VS): {"p2p", "p2l"}}
        elif n == 5:
            # Pl^1(5): "p2P constraints for the spoon are extracted with respect to multiple master objects,
            # i.e. the plate, virtual spoon, and virtual plate" ("the plate always remains on the table");
            # the plate also gets a p2P to its virtual plate.
            c = {(P, VS): {"p2p"}, (S, VS): {"p2p", "p2l"}, (S, VP): {"p2P"}, (P, VP): {"p2P"},
                 (S, P): {"p2p", "p2P"}}
        else:
            # Pl^1(6): plate -> vs p2p; spoon -> vp 2×p2P; spoon -> plate p2p; spoon -> vs p2p, p2P.
            # The spoon -> virtual plate pair is the paper's "redundant master-slave pair" of Pl^1(5)/(6).
            c = {(P, VS): {"p2p"}, (S, VP): {"p2P"}, (S, P): {"p2p"}, (S, VS): {"p2p", "p2P"}}
        return _spec(c, _SP_GRASPS, "loosely_coupled", "left_hand", c, _SP_NOT, optional={(P, VP), (S, VP)},
                     source=src)
    if style == 2:
        # Pl^2(6): plates start above the table, so "Bi-KVIL learns to eliminate the redundant master-slave
        # pairs related to the virtual plate and the associated p2P constraints" -> no edge to virtual_plate.
        c = {(P, VS): {"p2p"}, (S, VS): {"p2p", "p2P"}, (S, P): {"p2p", "p2P"}}
        return _spec(c, _SP_GRASPS, "loosely_coupled", "left_hand", c, _SP_NOT | {(S, VP), (P, VP)},
                     source=src)
    if style == 3:
        # Pl^3(6): the spoon lands anywhere on the plate, "so that the p2p constraints between the spoon and
        # its two masters are truncated and an additional p2P constraint is created":
        # plate -> vs p2p; spoon -> vs p2P; spoon -> plate 2×p2P.
        c = {(P, VS): {"p2p"}, (S, VS): {"p2P"}, (S, P): {"p2P"}}
        nc = {(S, P): {"p2p"}, (S, VS): {"p2p"}}
        return _spec(c, _SP_GRASPS, "loosely_coupled", "left_hand", c, _SP_NOT, optional={(P, VP), (S, VP)},
                     not_constraints=nc, source=src)
    if style == 4:
        # Pl^4(6): "the plate is constrained only by the table surface and the spoon follows its motion, so
        # that p2p are replaced by p2P constraints": plate -> vs 2×p2P; spoon -> vs 2×p2P; spoon -> plate
        # p2p, p2P.
        c = {(P, VS): {"p2P"}, (S, VS): {"p2P"}, (S, P): {"p2p", "p2P"}}
        nc = {(P, VS): {"p2p"}, (S, VS): {"p2p"}}
        return _spec(c, _SP_GRASPS, "loosely_coupled", "left_hand", c, _SP_NOT, optional={(P, VP), (S, VP)},
                     not_constraints=nc, source=src)
    # Pl^5(6): unimanual; the plate is static and the only master of the spoon: spoon -> plate p2p, 2×p2P.
    # The figure draws no spoon -> virtual spoon pair; our spoons start and end flat on the table, so a p2P to
    # the virtual spoon's plane holds in our data.
    c = {(S, P): {"p2p", "p2P"}}
    return _spec(c, {("left_hand", "spoon")}, "uncoordinated_unimanual", "left_hand", c,
                 {(P, S), (P, VP)}, static={P}, source=src, truncated={(S, VS)})


def _pour(liquid: str) -> dict:
    # Fig. 1: left hand grasps the cup, right hand the kettle (beer: the bottle). The cup is the master of
    # the pourer although it travels further: the invariance criterion picks it because it shows less
    # orientation variation (§VI-B). Pourer -> cup: p2p and p2c (spout/mouth to the cup's rim region and the
    # spout's path); the cup moves freely and gets a pose constraint to its virtual cup ("required to tilt
    # the cup in the Po_b task"). Kettle -> cup constraints make the hand groups loosely coupled; the hand
    # holding the master (left) is non-dominant.
    c_name, p_name = ("cup", "kettle") if liquid == "water" else ("glass", "beer_bottle")
    c = {(p_name, c_name): {"p2p", "p2c"}, (c_name, v(c_name)): {"pose"}}
    return _spec(c, {("left_hand", c_name), ("right_hand", p_name)}, "loosely_coupled", "right_hand", c,
                 not_edges={(c_name, p_name)}, truncated={(p_name, v(p_name))},
                 source=f"Fig. 1 (Po_{'w' if liquid == 'water' else 'b'}), §IV-B.3, §VI-B")


_TABLE_II = {
    # Pl_st(6): serving tray -> tablemat p2p, 2×p2P ("the target pose of the serving tray right above the
    # center of the tablemat"); both hands grasp the tray; symmetric coordination ("sym"); the virtual tray is
    # truncated ("Bi-KVIL truncates the virtual objects in the Pl_st, Pl_cb,pa, Pl_sp,pt and Pl_sp,ba tasks").
    "place_serving_tray": lambda: _spec(
        {("serving_tray", "tablemat"): {"p2p", "p2P"}},
        {("left_hand", "serving_tray"), ("right_hand", "serving_tray")}, "tightly_coupled_symmetric", None,
        {("serving_tray", "tablemat"): {"p2p", "p2P"}},
        {("serving_tray", v("serving_tray")), ("tablemat", "serving_tray")}, static={"tablemat"},
        source="Table II, Pl_st with 6 demos; §VI-B"),
    # Pl_cb,pa(8): pan -> potmat p2p, p2c, 2×p2P; cutboard -> pan p2p, p2P; left hand cutboard, right hand
    # pan; loosely coupled (the cutboard is constrained to the pan) -> the pan's hand is non-dominant.
    "place_cutboard_pan": lambda: _spec(
        {("pan", "potmat"): {"p2p", "p2c", "p2P"}, ("cutboard", "pan"): {"p2p", "p2P"}},
        {("left_hand", "cutboard"), ("right_hand", "pan")}, "loosely_coupled", "left_hand",
        {("pan", "potmat"): {"p2p", "p2c", "p2P"}, ("cutboard", "pan"): {"p2p", "p2P"}},
        {("pan", v("pan")), ("pan", "cutboard"), ("potmat", "pan")}, static={"potmat"},
        truncated={("cutboard", v("cutboard"))},
        source="Table II, Pl_cb,pa with 8 demos; §VI-B"),
    # Pl_sp,pt(6): plate -> tablemat 4×p2p; spoon -> tablemat p2p, p2P; spoon -> plate p2p, p2P; loosely
    # coupled (constraints between the grasped objects, and a shared master, the tablemat).
    "place_spoon_plate": lambda: _spec(
        {("plate", "tablemat"): {"p2p"}, ("spoon", "tablemat"): {"p2p", "p2P"}, ("spoon", "plate"): {"p2p", "p2P"}},
        {("left_hand", "spoon"), ("right_hand", "plate")}, "loosely_coupled", "left_hand",
        {("plate", "tablemat"): {"p2p"}, ("spoon", "tablemat"): {"p2p", "p2P"}, ("spoon", "plate"): {"p2p", "p2P"}},
        {("plate", "spoon"), ("tablemat", "plate"), ("tablemat", "spoon")}, static={"tablemat"},
        source="Table II, Pl_sp,pt with 6 demos; §VI-B",
        truncated={("plate", v("plate")), ("spoon", v("spoon"))}),
    # Pl_sp,ba(6): banana -> tablemat p2p, 2×p2P; spoon -> plate p2p, 2×p2P; "The master-slave pairs between
    # the hand groups are truncated as K-VIL finds no salient geometric constraint" -> uncoordinated bimanual.
    "place_spoon_banana": lambda: _spec(
        {("banana", "tablemat"): {"p2p", "p2P"}, ("spoon", "plate"): {"p2p", "p2P"}},
        {("left_hand", "spoon"), ("right_hand", "banana")}, "uncoordinated_bimanual", None,
        {("banana", "tablemat"): {"p2p", "p2P"}, ("spoon", "plate"): {"p2p", "p2P"}},
        {("tablemat", "banana"), ("plate", "spoon"), ("tablemat", "plate"),
         ("plate", "tablemat")}, static={"tablemat", "plate"},
        source="Table II, Pl_sp,ba with 6 demos; §VI-B",
        # between the hand groups and to the virtual banana our data keeps table-plane p2P constraints
        truncated={("spoon", "banana"), ("banana", "spoon"), ("banana", v("banana")), ("spoon", "tablemat"),
                   ("banana", "plate"), ("spoon", v("spoon"))}),
    # C_ta: listed among the evaluated tasks (§VI) but no HMSR is given in the paper. Our script: the right
    # hand wipes the (static, untracked) table with a sponge that stays on the table plane, so the only
    # possible master is the virtual sponge; no constraint type is stated by the paper.
    "clean_table": lambda: _spec(
        {("sponge", v("sponge"))}, {("right_hand", "sponge")}, "uncoordinated_unimanual", "right_hand", {},
        source="§VI task list (no figure); our script, see bikvil_synth.tasks.clean_table"),
}


def expected(task: str, n_demos: int = 6) -> dict:
    """The paper's expected result for ``task`` (see the module docstring for the keys)."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")
    if task.startswith("place_spoon_") and task[-1].isdigit():
        out = _place_spoon(int(task[-1]), int(n_demos))
    elif task.startswith("pour_"):
        out = _pour(task.split("_", 1)[1])
    else:
        out = _TABLE_II[task]()
    return copy.deepcopy(out)
