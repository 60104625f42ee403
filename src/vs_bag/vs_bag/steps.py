"""Episodes and steps of a recorded servo bag, streamed: the node graph's topics joined per measurement.

The contract (docs/node-graph.md) says which topic carries what. Topics are found by their relative
name (``/features``, ``/ns/features``; a controller's status is any ``.../status`` of type
ControllerStatus), so a namespace does not matter. The spine of the table is ``features``: one step
per measurement. The other streams are joined to it by what identifies a measurement:

- ``features_true``, ``episode_progress``, ``camera_pose``, ``cmd_twist`` (TwistStamped): the features'
  stamp, the measurement's (a camera pipeline keeps the image's stamp but numbers its frames as they
  come, so its iteration need not be the simulator's: ``iteration_true`` is); a plain Twist on
  ``cmd_twist`` answers the last measurement logged before it;
- the controller status: (episode, iteration) and the features' stamp (waiting and timeout statuses
  carry the node's clock instead and match nothing).

A bag from a camera pipeline may hold only ``features``, ``goal_features``, ``camera_info`` and
``cmd_twist``; the missing columns are NaN (or -1, "") and ``EpisodeStream.roles`` says which
streams the bag had. Rows are emitted as soon as every stream the bag has joined them, or at the
latest ``LAG`` measurements later, so memory stays bounded whatever the length of an episode.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from vs_interfaces.msg import ControllerStatus

from vs_graph import names
from vs_graph.convert import Intrinsics
from vs_bag.read import ALL, Bag, BagError, BagReader, Batch

FEATURE_POINTS = "vs_interfaces/msg/FeaturePoints"
LAG = 64
"""Measurements a joined stream may trail the features it answers (in lockstep: one)."""
ORPHAN_KEEP = 4 * LAG
"""Unmatched messages of a joined stream kept waiting for their measurement."""
HISTORY = 16
"""Goal and camera-info messages remembered, to give each episode the one in force at its start."""
RECENT = 4 * LAG
"""Measurements remembered to recognise a resent one."""

_STAMP = frozenset({"header.stamp"})
ROLES = {
    # role: (relative topic name, accepted types, fields to decode)
    "episode": (names.EPISODE, ("vs_interfaces/msg/EpisodeInfo",), ALL),
    "features": (names.FEATURES, (FEATURE_POINTS,), _STAMP | {"episode", "iteration", "u", "v", "depth"}),
    "features_true": (names.FEATURES_TRUE, (FEATURE_POINTS,), _STAMP | {"episode", "iteration", "u", "v", "depth"}),
    "goal": (names.GOAL_FEATURES, (FEATURE_POINTS,), frozenset({"u", "v", "depth"})),
    "camera_info": (names.CAMERA_INFO, ("sensor_msgs/msg/CameraInfo",), frozenset({"k"})),
    "pose": (names.CAMERA_POSE, ("geometry_msgs/msg/PoseStamped",), _STAMP | {"pose"}),
    "twist": (names.CMD_TWIST, ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist"),
              _STAMP | {"twist", "linear", "angular"}),
    "status": (names.STATUS.removeprefix("~/"), ("vs_interfaces/msg/ControllerStatus",),
               _STAMP | {"code", "law_status", "episode", "iteration", "error_px"}),
    "result": (names.EPISODE_RESULT, ("vs_interfaces/msg/EpisodeResult",), ALL),
    "progress": (names.EPISODE_PROGRESS, ("vs_interfaces/msg/EpisodeProgress",),
                 _STAMP | {"episode", "iteration", "halt_reason", "error_px"}),
}
JOINED = ("features_true", "pose", "twist", "status", "progress")
"""Streams joined to the features, one row per measurement."""

STATUS_ANSWERS = (ControllerStatus.OK, ControllerStatus.HALTED_SUCCESS, ControllerStatus.STALE_INPUT,
                  ControllerStatus.MALFORMED_INPUT, ControllerStatus.LAW_FAILURE)
"""ControllerStatus codes that answer a feature message; the waiting codes may too, but carry no
twist worth comparing."""


def role_of(topic: str, msgtype: str) -> str | None:
    """The contract role of a bag topic by its last name component, or None."""
    name = topic.rsplit("/", 1)[-1]
    for role, (relative, types, _) in ROLES.items():
        if name == relative and (role != "status" or msgtype in types):
            return role
    return None


# --- what one episode is --------------------------------------------------------------------------

@dataclass
class EpisodeContext:
    """One episode of a bag: what it is (EpisodeInfo fields, goal, intrinsics), what was recorded of
    it (``steps``, ``result``: the EpisodeResult fields) and what is missing (``problems``)."""

    bag: Bag
    episode: int
    info: dict | None = None
    goal_xy: np.ndarray | None = None  # (N, 2) image coordinates of the goal features [px]
    goal_depth: np.ndarray | None = None  # (N,) [m], empty when the goal carries none
    intrinsics: Intrinsics | None = None
    steps: int = 0
    first_iteration: int | None = None
    last_iteration: int | None = None
    result: dict | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def method(self) -> str | None:
        for src in (self.result, self.info):
            if src and src.get("method"):
                return src["method"]
        return None

    def label(self) -> str:
        src = self.info or self.result
        if not src:
            return f"episode {self.episode}"
        return (f"episode {self.episode}: {src.get('method', '?')} {src.get('task', '?')}={src.get('value', float('nan')):g}, "
                f"noise {src.get('noise_px', float('nan')):g} px, depth {src.get('depth_mode', '?')}, "
                f"trial {src.get('trial', '?')}")


@dataclass
class Steps:
    """Consecutive measurements of one episode. ``columns`` (all with leading axis n):

    iteration, stamp_ns, log_ns (n,) int64; x, y, depth (n, N) [px, px, m] of ``features`` (image
    coordinates as recorded; depth NaN when absent); iteration_true (n,) (-1: none), x_true, y_true,
    depth_true (n, N) of ``features_true``; position (n, 3) [m] and orientation (n, 4) (x, y, z, w) of ``camera_pose``;
    twist (n, 6) [m/s, rad/s] of ``cmd_twist``; status_code, law_status (n,) int (-1: none),
    status_error_px (n,) [px]; progress_halt (n,) object ("" none), progress_error_px (n,) [px].
    """

    ctx: EpisodeContext
    columns: dict[str, np.ndarray]

    def __len__(self) -> int:
        return int(self.columns["iteration"].size)


@dataclass
class EpisodeEnd:
    """The bag is read: ``ctx`` is final (its result, if the bag has one, is in ``ctx.result``)."""

    ctx: EpisodeContext


Event = Steps | EpisodeEnd


# --- the stream -----------------------------------------------------------------------------------

class EpisodeStream:
    """Iterate the ``Steps`` of every episode of ``bag`` in order, then an ``EpisodeEnd`` per episode.

    ``steps=False`` decodes only what identifies episodes and results (for ``info``). After
    iteration: ``reader`` (topics and file statuses), ``roles`` (role -> topic found), ``contexts``,
    ``orphans`` (role -> messages that matched no measurement), ``problems``.
    """

    def __init__(self, bag: Bag, steps: bool = True):
        self.bag = bag
        self.want_steps = steps
        self.roles: dict[str, str] = {}
        self.ignored: list[str] = []
        self.reader = BagReader(bag, self._select)
        self.contexts: dict[int, EpisodeContext] = {}
        self.orphans: dict[str, int] = {}
        self.problems: list[str] = []
        self._infos: dict[int, dict] = {}
        self._results: dict[int, dict] = {}
        self._goals = _History()
        self._cameras = _History()
        self._spine = _Table()
        self._partners = {role: _Table() for role in JOINED}
        self._seq = 0
        self._twist_by_order = False
        self._recent = np.zeros(0, dtype=np.int64)  # keys of the last measurements seen
        self.duplicates = 0
        """Feature messages that repeated a measurement already seen (resent in lockstep)."""
        # the joined streams the bag declares (metadata.yaml, MCAP summary): a measurement waits for
        # them even before their first message (a channel is announced with its first message)
        self._declared = {role_of(t, m) for t, m in self.reader.declared_topics().items()} & set(JOINED)

    def _select(self, topic: str, msgtype: str):
        role = role_of(topic, msgtype)
        if role is None:
            return None
        relative, types, fields = ROLES[role]
        if msgtype not in types:
            raise BagError(self.bag.path, f"topic {topic} has type {msgtype}; the node graph's {relative} is "
                                          f"{' or '.join(types)}")
        if role in self.roles:
            self.ignored.append(topic)
            return None
        if not self.want_steps and role not in ("episode", "features", "result"):
            self.roles[role] = topic
            return None
        self.roles[role] = topic
        if not self.want_steps and role == "features":
            return frozenset({"episode", "iteration"})
        return fields

    def __iter__(self) -> Iterator[Event]:
        for batches in self.reader:
            by_role = {}
            for b in batches:
                role = role_of(b.topic, b.msgtype)
                if role is not None and self.roles.get(role) == b.topic:
                    by_role[role] = b
            yield from self._chunk(by_role)
        yield from self._emit(final=True)
        for role, table in self._partners.items():
            if len(table):
                self.orphans[role] = self.orphans.get(role, 0) + len(table)
        for episode in self._results:
            if episode not in self.contexts:
                ctx = self._context(episode, None)
                ctx.problems.append("an episode_result but no measurement was recorded")
        for ctx in sorted(self.contexts.values(), key=lambda c: c.episode):
            ctx.result = self._results.get(ctx.episode)
            if ctx.info is None:
                ctx.info = self._infos.get(ctx.episode)
            yield EpisodeEnd(ctx)

    # --- one chunk --------------------------------------------------------------------------------

    def _chunk(self, by_role: dict[str, Batch]) -> Iterator[Event]:
        if "episode" in by_role:
            for row in _rows(by_role["episode"]):
                self._infos[int(row["episode"])] = row
        if "goal" in by_role:
            b = by_role["goal"]
            u, v, d = (_matrix(b.columns[k]) for k in ("u", "v", "depth"))
            for i in range(len(b)):
                width = _width(u[i])
                self._goals.add(int(b.log_ns[i]), (np.stack([u[i, :width], v[i, :width]], -1), d[i, :_width(d[i])]))
        if "camera_info" in by_role:
            b = by_role["camera_info"]
            k = b.columns["k"]
            for i in range(len(b)):
                try:
                    value = Intrinsics(fx=float(k[i, 0]), fy=float(k[i, 4]), cx=float(k[i, 2]), cy=float(k[i, 5]))
                except ValueError as exc:
                    self.problems.append(f"camera_info at log time {int(b.log_ns[i])} ns ignored: {exc}")
                    continue
                self._cameras.add(int(b.log_ns[i]), value)
        if "result" in by_role:
            for row in _rows(by_role["result"]):
                self._results[int(row["episode"])] = row
        if "features" in by_role:
            self._add_spine(by_role["features"])
        for role in JOINED:
            if role in by_role:
                self._add_partner(role, by_role[role])
        yield from self._emit(final=False)
        self._trim()

    def _trim(self) -> None:
        """Drop the oldest unmatched messages beyond ORPHAN_KEEP per joined stream (memory bound,
        also for a bag whose features never come)."""
        for role, table in self._partners.items():
            extra = len(table) - ORPHAN_KEEP
            if extra > 0:
                self.orphans[role] = self.orphans.get(role, 0) + extra
                table.drop(extra)

    def _add_spine(self, b: Batch) -> None:
        c = b.columns
        episode = c["episode"].astype(np.int64)
        iteration = c["iteration"].astype(np.int64)
        # a measurement resent by the simulator (its answer was late) is the same measurement
        key = _pair_key(episode, iteration)
        fresh = np.zeros(key.size, dtype=bool)
        fresh[np.unique(key, return_index=True)[1]] = True
        fresh &= ~np.isin(key, self._recent)
        self.duplicates += int(np.count_nonzero(~fresh))
        n = int(np.count_nonzero(fresh))
        if n == 0:
            return
        self._recent = np.concatenate([self._recent, key[fresh]])[-RECENT:]
        episode, iteration, log_ns = episode[fresh], iteration[fresh], b.log_ns[fresh]
        cols = {"episode": episode, "iteration": iteration, "log_ns": log_ns,
                "seq": np.arange(self._seq, self._seq + n, dtype=np.int64)}
        self._seq += n
        if self.want_steps:
            cols["stamp_ns"] = _stamp(c)[fresh]
            x = _matrix(c["u"])[fresh]
            cols["x"], cols["y"] = x, _pad(_matrix(c["v"])[fresh], x.shape[1])
            cols["depth"] = _pad(_matrix(c["depth"])[fresh], x.shape[1])
        # episodes are bound to the goal and intrinsics in force at their first measurement
        starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
        for i in starts:
            e = int(episode[i])
            if e not in self.contexts:
                self._context(e, int(log_ns[i]))
        self._spine.append(cols)

    def _context(self, episode: int, log_ns: int | None) -> EpisodeContext:
        ctx = EpisodeContext(self.bag, episode, info=self._infos.get(episode))
        goal = self._goals.at(log_ns)
        if goal is not None:
            ctx.goal_xy, ctx.goal_depth = goal
        ctx.intrinsics = self._cameras.at(log_ns)
        self.contexts[episode] = ctx
        return ctx

    def _add_partner(self, role: str, b: Batch) -> None:
        c = b.columns
        cols: dict[str, np.ndarray] = {"log_ns": b.log_ns}
        if role == "features_true":
            cols["key"] = _stamp(c)
            cols["iteration_true"] = c["iteration"].astype(np.int64)
            x = _matrix(c["u"])
            cols["x_true"], cols["y_true"] = x, _pad(_matrix(c["v"]), x.shape[1])
            cols["depth_true"] = _pad(_matrix(c["depth"]), x.shape[1])
        elif role == "progress":
            cols["key"] = _stamp(c)
            cols["progress_halt"] = c["halt_reason"]
            cols["progress_error_px"] = c["error_px"].astype(float)
        elif role == "status":
            keep = np.isin(c["code"], STATUS_ANSWERS)
            cols = {"log_ns": b.log_ns[keep], "key": _pair_key(c["episode"], c["iteration"])[keep],
                    "status_stamp": _stamp(c)[keep], "status_code": c["code"][keep].astype(np.int64),
                    "law_status": c["law_status"][keep].astype(np.int64),
                    "status_error_px": c["error_px"][keep].astype(float)}
        elif role == "pose":
            cols["key"] = _stamp(c)
            cols["position"] = np.stack([c[f"pose.position.{a}"] for a in "xyz"], -1).astype(float)
            cols["orientation"] = np.stack([c[f"pose.orientation.{a}"] for a in "xyzw"], -1).astype(float)
        elif role == "twist":
            prefix = "twist." if "twist.linear.x" in c else ""
            cols["twist"] = np.stack([c[f"{prefix}{p}.{a}"] for p in ("linear", "angular") for a in "xyz"], -1).astype(float)
            self._twist_by_order = not prefix
            if prefix:
                cols["key"] = _stamp(c)
            else:  # plain Twist: it answers the last measurement logged before it
                spine_log = self._spine.get("log_ns")
                pos = np.searchsorted(spine_log, b.log_ns, side="right") - 1
                first = int(self._spine.get("seq")[0]) if len(self._spine) else self._seq
                cols["key"] = np.where(pos >= 0, first + pos, -1)
        self._partners[role].append(cols)

    # --- joining and emitting ---------------------------------------------------------------------

    def _emit(self, final: bool) -> Iterator[Event]:
        spine = self._spine
        n = len(spine)
        if n == 0:
            return
        if not self.want_steps:
            cut = n
            self._count_steps(spine.columns, cut)
            spine.drop(cut)
            return
        present = [r for r in JOINED if r in self.roles or r in self._declared]
        matches = {}
        complete = np.ones(n, dtype=bool)
        for role in present:
            idx = self._match(role)
            matches[role] = idx
            complete &= idx >= 0
        if final:
            cut = n
        else:  # a complete measurement also waits for the next one: a stream may be announced late
            complete[-1] = False
            leading = int(np.argmin(complete))
            cut = max(leading, n - LAG)
        if cut <= 0:
            return
        cols = {k: spine.columns[k][:cut] for k in ("iteration", "stamp_ns", "log_ns", "x", "y", "depth")}
        self._fill(cols, matches, cut)
        episode = spine.columns["episode"][:cut]
        self._count_steps(spine.columns, cut)
        bounds = np.flatnonzero(episode[1:] != episode[:-1]) + 1
        for sel in np.split(np.arange(cut), bounds):
            e = int(episode[sel[0]])
            part = {k: v[sel[0]:sel[-1] + 1] for k, v in cols.items()}
            yield Steps(self.contexts[e], part)
        spine.drop(cut)
        for role in present:
            used = matches[role][:cut]
            self._partners[role].remove(used[used >= 0])

    def _count_steps(self, columns: dict, cut: int) -> None:
        episode = columns["episode"][:cut]
        iteration = columns["iteration"][:cut]
        for e in np.unique(episode):
            ctx = self.contexts[int(e)]
            its = iteration[episode == e]
            ctx.steps += int(its.size)
            lo, hi = int(its.min()), int(its.max())
            ctx.first_iteration = lo if ctx.first_iteration is None else min(ctx.first_iteration, lo)
            ctx.last_iteration = hi if ctx.last_iteration is None else max(ctx.last_iteration, hi)

    def _match(self, role: str) -> np.ndarray:
        """For each pending measurement, the row of ``role``'s table answering it, or -1."""
        part = self._partners[role]
        spine = self._spine.columns
        if not len(part):
            return np.full(len(self._spine), -1, dtype=np.int64)
        if role == "status":
            spine_key = _pair_key(spine["episode"], spine["iteration"])
        elif role == "twist" and self._twist_by_order:
            spine_key = spine["seq"]
        else:
            spine_key = spine["stamp_ns"]
        keys = part.columns["key"]
        valid = None
        if role == "status":  # the status must also carry the measurement's stamp
            at = _last_match(keys, spine_key)
            hit = at >= 0
            valid = np.zeros(keys.size, dtype=bool)
            valid[hit] = part.columns["status_stamp"][hit] == spine["stamp_ns"][at[hit]]
        return _last_match(spine_key, keys, valid)

    def _fill(self, cols: dict, matches: dict, cut: int) -> None:
        n_points = cols["x"].shape[1]
        defaults = {
            "iteration_true": -1,
            "x_true": np.nan, "y_true": np.nan, "depth_true": np.nan, "position": np.nan, "orientation": np.nan,
            "twist": np.nan, "status_code": -1, "law_status": -1, "status_error_px": np.nan,
            "progress_halt": "", "progress_error_px": np.nan,
        }
        shapes = {"x_true": (n_points,), "y_true": (n_points,), "depth_true": (n_points,), "position": (3,),
                  "orientation": (4,), "twist": (6,)}
        sources = {"iteration_true": "features_true", "x_true": "features_true", "y_true": "features_true",
                   "depth_true": "features_true",
                   "position": "pose", "orientation": "pose", "twist": "twist", "status_code": "status",
                   "law_status": "status", "status_error_px": "status", "progress_halt": "progress",
                   "progress_error_px": "progress"}
        for name, default in defaults.items():
            shape = (cut,) + shapes.get(name, ())
            dtype = object if isinstance(default, str) else (np.int64 if isinstance(default, int) else float)
            out = np.full(shape, default, dtype=dtype)
            role = sources[name]
            if role in matches:
                idx = matches[role][:cut]
                hit = idx >= 0
                if not hit.any():
                    cols[name] = out
                    continue
                values = self._partners[role].columns[name][idx[hit]]
                if values.ndim == 2 and values.shape[1] != out.shape[1]:
                    values = _pad(values, out.shape[1])
                out[hit] = values
            cols[name] = out


def _last_match(queries: np.ndarray, keys: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """For each of ``queries``, the index of the last element of ``keys`` equal to it (among the
    ``valid`` ones when given), or -1."""
    candidates = np.arange(keys.size) if valid is None else np.flatnonzero(valid)
    if candidates.size == 0:
        return np.full(queries.size, -1, dtype=np.int64)
    k = keys[candidates]
    order = np.argsort(k, kind="stable")
    sk = k[order]
    last = np.r_[sk[1:] != sk[:-1], True]
    unique, rows = sk[last], candidates[order[last]]
    pos = np.minimum(np.searchsorted(unique, queries), unique.size - 1)
    return np.where(unique[pos] == queries, rows[pos], -1).astype(np.int64)


class _Table:
    """Columns of pending rows (all with the same leading length)."""

    def __init__(self):
        self.columns: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        for v in self.columns.values():
            return int(v.shape[0])
        return 0

    def get(self, name: str) -> np.ndarray:
        return self.columns.get(name, np.zeros(0, dtype=np.int64))

    def append(self, cols: dict[str, np.ndarray]) -> None:
        if not self.columns:
            self.columns = dict(cols)
            return
        for k, v in cols.items():
            old = self.columns[k]
            if old.ndim == 2 and v.ndim == 2 and old.shape[1] != v.shape[1]:
                width = max(old.shape[1], v.shape[1])
                old, v = _pad(old, width), _pad(v, width)
            self.columns[k] = np.concatenate([old, v])

    def drop(self, n: int) -> None:
        self.columns = {k: v[n:] for k, v in self.columns.items()}

    def remove(self, rows: np.ndarray) -> None:
        if rows.size:
            keep = np.ones(len(self), dtype=bool)
            keep[rows] = False
            self.columns = {k: v[keep] for k, v in self.columns.items()}


class _History:
    """The last few values of a latched topic with their log times."""

    def __init__(self):
        self.items: list[tuple[int, object]] = []

    def add(self, log_ns: int, value) -> None:
        self.items.append((log_ns, value))
        del self.items[:-HISTORY]

    def at(self, log_ns: int | None):
        """The value in force at ``log_ns``: the last one logged at or before it, else the first."""
        if not self.items:
            return None
        if log_ns is None:
            return self.items[-1][1]
        before = [v for t, v in self.items if t <= log_ns]
        return before[-1] if before else self.items[0][1]


def _stamp(c: dict) -> np.ndarray:
    return c["header.stamp.sec"].astype(np.int64) * 1_000_000_000 + c["header.stamp.nanosec"].astype(np.int64)


def _pair_key(episode: np.ndarray, iteration: np.ndarray) -> np.ndarray:
    return (np.asarray(episode, dtype=np.int64) << 32) | np.asarray(iteration, dtype=np.int64)


def _matrix(col: np.ndarray) -> np.ndarray:
    """A sequence column as a float matrix (n, N), NaN-padded when message lengths differ."""
    if col.dtype != object:
        return col.astype(float, copy=False).reshape(col.shape[0], -1)
    width = max((len(v) for v in col), default=0)
    out = np.full((col.size, width), np.nan)
    for i, v in enumerate(col):
        out[i, :len(v)] = v
    return out


def _pad(a: np.ndarray, width: int) -> np.ndarray:
    """A float matrix (n, m) as (n, width): NaN-padded or cut."""
    if a.shape[1] == width:
        return a
    out = np.full((a.shape[0], width), np.nan, dtype=float)
    m = min(width, a.shape[1])
    out[:, :m] = a[:, :m]
    return out


def _width(row: np.ndarray) -> int:
    """Number of leading non-NaN values of a padded row."""
    nan = np.flatnonzero(np.isnan(row))
    return int(nan[0]) if nan.size else int(row.size)


def _rows(b: Batch) -> list[dict]:
    """The messages of a batch as dicts of plain values (for the few-message topics)."""
    out = []
    for i in range(len(b)):
        row = {}
        for path, col in b.columns.items():
            v = col[i]
            row[path] = v.item() if isinstance(v, np.generic) else v
        row["log_ns"] = int(b.log_ns[i])
        out.append(row)
    return out
