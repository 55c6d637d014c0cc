"""Pictures of a task model: the HMSR graph as the paper draws it (matplotlib, SVG or PNG).

Layout (a small layered layout, no graphviz): one row per ``level`` (top-level masters at the top), hands in the
bottom row; within a row nodes are ordered by the barycentre of their neighbours in the rows around (a few
down-and-up sweeps), which keeps edges from crossing in the usual graphs.

Style after the paper's figures: static objects (and virtual objects) blue, moving objects green, hands red;
virtual objects with a dashed outline; constraint edges blue arrows slave → master labelled with the constraint
types and counts ("2×p2p, p2P"); grasp edges orange ("grasp"); the tightly-coupled symmetric coordination as a
purple double-headed dashed edge between the hands. The 3-D constraint picture lives in ``render_constraints``.
"""
from __future__ import annotations

import tempfile
import threading
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Ellipse, FancyArrowPatch, Patch  # noqa: E402

from bikvil_proto.model import TaskModel  # noqa: E402

#: order of constraint types in labels (the priority order of the paper)
TYPE_ORDER = ("p2p", "p2l", "p2P", "p2c", "p2S", "pose")
FILL = {"static": "#cfdcf5", "moving": "#cdebcf", "hand": "#f6cfcf"}
EDGE_COLOURS = {"constraint": "#2b55c7", "grasp": "#f08a00", "symmetric": "#8e3bb5"}


@dataclass
class GraphStyle:
    """Sizes of the graph picture (data units: rows are 1.6 apart)."""

    node_width: float = 1.7      #: ellipse width of a node
    node_height: float = 0.72    #: ellipse height of a node
    column_gap: float = 2.3      #: horizontal distance of neighbouring nodes in a row
    row_gap: float = 1.6         #: vertical distance of rows
    font_size: float = 9.0       #: node label size (points)
    sweeps: int = 4              #: barycentre ordering sweeps


def constraint_label(types: list[str]) -> str:
    """``['p2p', 'p2P', 'p2p'] -> '2×p2p, p2P'`` (types in priority order)."""
    c = Counter(types)
    order = [t for t in TYPE_ORDER if t in c] + sorted(t for t in c if t not in TYPE_ORDER)
    return ", ".join(f"{c[t]}×{t}" if c[t] > 1 else t for t in order)


def _rows(model: TaskModel) -> dict[str, int]:
    """Row of every node: its level; hands in the row below every other node."""
    others = [o.level for o in model.objects if o.kind != "hand"]
    bottom = (max(others) + 1) if others else 0
    rows = {}
    for o in model.objects:
        rows[o.name] = max(bottom, o.level) if o.kind == "hand" else o.level
    for e in model.edges:   # nodes an edge names but the object list misses still get drawn
        for n in (e.master, e.slave):
            rows.setdefault(n, bottom if n.endswith("_hand") else 0)
    return rows


def layout(model: TaskModel, style: GraphStyle | None = None) -> dict[str, tuple[float, float]]:
    """(x, y) of every node: rows by level, order in a row by neighbour barycentres."""
    st = style or GraphStyle()
    rows = _rows(model)
    nbrs: dict[str, set[str]] = defaultdict(set)
    for e in model.edges:
        nbrs[e.master].add(e.slave)
        nbrs[e.slave].add(e.master)
    kind = {o.name: o.kind for o in model.objects}
    by_row: dict[int, list[str]] = defaultdict(list)
    for n, r in rows.items():
        by_row[r].append(n)
    # start: real objects before virtual ones, then by name; hands left before right
    for r in by_row:
        by_row[r].sort(key=lambda n: (kind.get(n) == "virtual", n))
    pos_in_row = {n: float(i) - (len(by_row[rows[n]]) - 1) / 2 for r in by_row for i, n in enumerate(by_row[r])}
    levels = sorted(by_row)
    for sweep in range(st.sweeps):
        seq = levels[1:] if sweep % 2 == 0 else levels[::-1][1:]
        for r in seq:
            ref = [n for n in by_row[r]]

            def bary(n: str) -> float:
                ns = [m for m in nbrs[n] if (rows[m] < r if sweep % 2 == 0 else rows[m] > r)]
                return sum(pos_in_row[m] for m in ns) / len(ns) if ns else pos_in_row[n]
            ref.sort(key=lambda n: (bary(n), pos_in_row[n]))
            by_row[r] = ref
            for i, n in enumerate(ref):
                pos_in_row[n] = float(i) - (len(ref) - 1) / 2
    return {n: (pos_in_row[n] * st.column_gap, -rows[n] * st.row_gap) for n in rows}


def _boundary(p, q, a, b):
    """The point where the segment from ellipse centre p (semi-axes a, b) towards q leaves the ellipse."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    t = 1.0 / max(((dx / a) ** 2 + (dy / b) ** 2) ** 0.5, 1e-9)
    return p[0] + t * dx, p[1] + t * dy


def _bezier(p, q, rad: float, n: int = 25):
    """Points of matplotlib's ``arc3,rad`` path from p to q (a quadratic Bézier; control point off the middle)."""
    cx = (p[0] + q[0]) / 2 + rad * (q[1] - p[1])
    cy = (p[1] + q[1]) / 2 - rad * (q[0] - p[0])
    out = []
    for i in range(n + 1):
        t = i / n
        out.append(((1 - t) ** 2 * p[0] + 2 * (1 - t) * t * cx + t * t * q[0],
                    (1 - t) ** 2 * p[1] + 2 * (1 - t) * t * cy + t * t * q[1]))
    return out


def _hits(p, q, rad, pos, skip, st: GraphStyle) -> int:
    """How many nodes other than ``skip`` the path p → q (arc3 with ``rad``) passes through."""
    pts = _bezier(p, q, rad)
    hit = 0
    for n, c in pos.items():
        if n in skip:
            continue
        if any(((x - c[0]) / (st.node_width / 2 + 0.15)) ** 2 + ((y - c[1]) / (st.node_height / 2 + 0.15)) ** 2 < 1
               for x, y in pts):
            hit += 1
    return hit


def _route(p, q, pos, skip, st: GraphStyle, prefer: float) -> float:
    """The straightest arc (rad) from p to q that passes through no other node (the least-crossing if none)."""
    cands = [0.0] + [r * sg for r in (0.25, 0.4, 0.6, 0.85) for sg in ((1, -1) if prefer >= 0 else (-1, 1))]
    return min(cands, key=lambda r: (_hits(p, q, r, pos, skip, st), abs(r)))


def _label_box(x: float, y: float, label: str, st: GraphStyle) -> tuple[float, float, float, float]:
    """Approximate half extents of a label in data units (1 unit ≈ 76 pt at the figure scale used)."""
    return x, y, 0.5 * (0.0085 * st.font_size * len(label) + 0.08), 0.5 * (0.022 * st.font_size + 0.04)


def _label_spot(p0, p1, rad: float, label: str, placed: list, pos: dict, st: GraphStyle) -> tuple[float, float]:
    """A point on the edge's path (middle first, then further out) where the label overlaps no placed label
    and no node; the middle if none is free. The chosen box is appended to ``placed``."""
    path = _bezier(p0, p1, rad, 20)
    a, b = st.node_width / 2, st.node_height / 2
    best = None
    for i in (10, 8, 12, 6, 14, 5, 15, 4, 16):
        x, y, hw, hh = box = _label_box(*path[i], label, st)
        clash = any(abs(x - px) < hw + pw and abs(y - py) < hh + ph for px, py, pw, ph in placed)
        clash = clash or any(((x - c[0]) / (a + hw * 0.8)) ** 2 + ((y - c[1]) / (b + hh)) ** 2 < 1
                             for c in pos.values())
        if not clash:
            best = box
            break
    if best is None:
        best = _label_box(*path[10], label, st)
    placed.append(best)
    return best[0], best[1]


def node_label(name: str) -> str:
    """``virtual_plate`` → ``virtual\\nplate``; ``left_hand`` → ``left\\nhand``."""
    if name.startswith("virtual_"):
        return "virtual\n" + name[len("virtual_"):]
    if name.endswith("_hand"):
        return name[: -len("_hand")] + "\nhand"
    return name


def draw_graph(model: TaskModel, out: str | Path, style: GraphStyle | None = None, title: str | None = None) -> Path:
    """Draw the HMSR graph of ``model`` into ``out`` (format from the suffix: .svg, .png, .pdf)."""
    st = style or GraphStyle()
    pos = layout(model, st)
    kinds = {o.name: o for o in model.objects}
    xs = [p[0] for p in pos.values()] or [0.0]
    ys = [p[1] for p in pos.values()] or [0.0]
    w = max(xs) - min(xs) + st.node_width + 2.6
    h = max(ys) - min(ys) + st.node_height + 2.2
    fig, ax = plt.subplots(figsize=(max(4.8, w * 1.05), max(3.6, h * 1.05)))
    ax.set_aspect("equal")
    ax.axis("off")
    a, b = st.node_width / 2, st.node_height / 2
    # edges first, below the nodes
    pairs = Counter((e.slave, e.master) for e in model.edges)
    placed: list[tuple[float, float, float, float]] = []   # label boxes (x, y, half width, half height)
    seen: Counter = Counter()
    for e in model.edges:
        if e.slave not in pos or e.master not in pos:
            continue
        ps, pm = pos[e.slave], pos[e.master]
        k = seen[(e.slave, e.master)]
        seen[(e.slave, e.master)] += 1
        rad = 0.0
        if pairs[(e.slave, e.master)] > 1:
            rad = 0.25 * (k - (pairs[(e.slave, e.master)] - 1) / 2) * 2
        if rad == 0.0:
            rad = _route(ps, pm, pos, {e.slave, e.master}, st, prefer=1.0 if ps[0] <= pm[0] else -1.0)
        p0, p1 = _boundary(ps, pm, a, b), _boundary(pm, ps, a, b)
        colour = EDGE_COLOURS["grasp" if e.kind == "grasp" else "constraint"]
        ax.add_patch(FancyArrowPatch(p0, p1, arrowstyle="-|>", mutation_scale=14, color=colour,
                                     lw=2.2 if e.kind == "grasp" else 1.6, connectionstyle=f"arc3,rad={rad}",
                                     shrinkA=0, shrinkB=0, zorder=1))
        label = "grasp" if e.kind == "grasp" else constraint_label([c.type for c in e.constraints])
        if e.kind == "grasp" and e.constraints:
            label += ", " + constraint_label([c.type for c in e.constraints])
        if label:
            mx, my = _label_spot(p0, p1, rad, label, placed, pos, st)
            ax.text(mx, my, label, ha="center", va="center", fontsize=st.font_size - 1, color=colour, zorder=3,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85))
    coord = model.coordination
    for pair in coord.symmetric_pairs if coord.strategy == "tightly_coupled_symmetric" else []:
        if len(pair) == 2 and all(n in pos for n in pair):
            (x0, y0), (x1, y1) = sorted((pos[pair[0]], pos[pair[1]]))
            p0, p1 = (x0, y0 - b), (x1, y1 - b)            # from the bottom of one hand to the other's
            ax.add_patch(FancyArrowPatch(p0, p1, arrowstyle="<|-|>", mutation_scale=14, lw=2.0, ls="--",
                                         color=EDGE_COLOURS["symmetric"], connectionstyle="arc3,rad=0.3",
                                         zorder=1))
            ax.text((x0 + x1) / 2, (y0 + y1) / 2 - b - 0.15 * (x1 - x0), "symmetric", ha="center", va="center",
                    fontsize=st.font_size - 1, color=EDGE_COLOURS["symmetric"], zorder=3,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.85))
    for n, (x, y) in pos.items():
        o = kinds.get(n)
        kind = o.kind if o else ("hand" if n.endswith("_hand") else "object")
        fill = FILL["hand"] if kind == "hand" else FILL["static"] if (kind == "virtual" or (o and o.static)) \
            else FILL["moving"]
        dashed = kind == "virtual"
        ax.add_patch(Ellipse((x, y), st.node_width, st.node_height, fc=fill, zorder=2,
                             ec="#b03030" if dashed else "#333333", lw=1.4 if dashed else 1.0,
                             ls=(0, (4, 2)) if dashed else "-"))
        ax.text(x, y, node_label(n), ha="center", va="center", fontsize=st.font_size, zorder=4,
                linespacing=0.95)
    ax.set_xlim(min(xs) - a - 1.2, max(xs) + a + 1.2)
    ax.set_ylim(min(ys) - b - 1.1, max(ys) + b + 0.3)
    strategy = coord.strategy.replace("_", " ")
    roles = f" — dominant {coord.dominant}" if coord.dominant else ""
    ax.set_title(title or f"{model.task}: HMSR from {model.n_demos} demo{'s' if model.n_demos != 1 else ''}\n"
                 f"{strategy}{roles}", fontsize=st.font_size + 1)
    handles = [Patch(fc=FILL["static"], ec="#333333", label="static object"),
               Patch(fc=FILL["static"], ec="#b03030", ls=(0, (4, 2)), lw=1.4, label="virtual (initial state)"),
               Patch(fc=FILL["moving"], ec="#333333", label="moving object"),
               Patch(fc=FILL["hand"], ec="#333333", label="hand"),
               Line2D([], [], color=EDGE_COLOURS["constraint"], lw=1.6, label="constraints (slave → master)"),
               Line2D([], [], color=EDGE_COLOURS["grasp"], lw=2.2, label="grasp")]
    if coord.strategy == "tightly_coupled_symmetric":
        handles.append(Line2D([], [], color=EDGE_COLOURS["symmetric"], lw=2.0, ls="--", label="symmetric"))
    ax.legend(handles=handles, loc="lower center", ncol=4, fontsize=st.font_size - 2, frameon=False,
              bbox_to_anchor=(0.5, -0.02))
    return _save(fig, out)


_SVG_LOCK = threading.Lock()
_SVG_CACHE: dict[tuple[str, int], bytes] = {}


def graph_svg(model: TaskModel, revision: int) -> bytes:
    """The SVG bytes of :func:`draw_graph` for revision ``revision`` of a task (rendered once per revision;
    pyplot is not thread-safe, so one render at a time)."""
    with _SVG_LOCK:
        key = (model.task, revision)
        if key not in _SVG_CACHE:
            with tempfile.TemporaryDirectory() as d:
                _SVG_CACHE.clear()          # keep only the latest pictures
                _SVG_CACHE[key] = draw_graph(model, Path(d) / "graph.svg").read_bytes()
        return _SVG_CACHE[key]


def _save(fig, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plt.rcParams["svg.hashsalt"] = "bikvil"   # the same model gives the same SVG bytes
    meta = {"Date": None} if out.suffix.lower() in (".svg", ".pdf") else {}
    fig.savefig(out, bbox_inches="tight", dpi=130, metadata=meta)
    plt.close(fig)
    return out
