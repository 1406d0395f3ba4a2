"""A small offline TF buffer: static and dynamic transforms, chain lookup, interpolation.

It answers ``target_from_source`` at a stamp the way tf2 does: frames form a tree of
``parent_from_child`` edges; a lookup walks from both frames to their common ancestor and
composes the edges. Dynamic edges are interpolated between the two samples around the stamp
(linear translation, slerp rotation); a stamp of 0 means "latest", as in tf2. A single-hop
static lookup returns exactly :func:`comgrasp.transforms.matrix_from_tq` of the recorded
translation and quaternion, the same bits the online loop computes.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from comgrasp.errors import SessionError
from comgrasp.numerics import dot, matmul, norm
from comgrasp.records import Transform
from comgrasp.transforms import FloatArray, invert, matrix_from_tq


class TransformLookupError(SessionError):
    """A transform cannot be looked up: unknown frame, no chain, or stamp out of range."""


def _strip(frame: str) -> str:
    return frame.lstrip("/")


def slerp(q0: FloatArray, q1: FloatArray, ratio: float) -> FloatArray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w), shortest path."""
    a = q0 / norm(q0)
    b = q1 / norm(q1)
    cos_t = dot(a, b)
    if cos_t < 0.0:
        b = -b
        cos_t = -cos_t
    if cos_t > 0.9995:
        out = a + ratio * (b - a)
        return np.asarray(out / norm(out), dtype=np.float64)
    theta = math.acos(min(cos_t, 1.0))
    s = math.sin(theta)
    out = (math.sin((1.0 - ratio) * theta) / s) * a + (math.sin(ratio * theta) / s) * b
    return np.asarray(out, dtype=np.float64)


@dataclass
class _Edge:
    """The transforms ``parent_from_child`` of one child frame, static or time-sorted."""

    parent: str
    static: Transform | None = None
    stamps: list[int] = field(default_factory=list)
    samples: list[Transform] = field(default_factory=list)

    def add(self, tf: Transform, *, static: bool) -> None:
        if static:
            self.static = tf
            return
        i = bisect.bisect_left(self.stamps, tf.stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == tf.stamp_ns:
            self.samples[i] = tf
            return
        self.stamps.insert(i, tf.stamp_ns)
        self.samples.insert(i, tf)

    def matrix(self, stamp_ns: int, child: str, tolerance_ns: int) -> FloatArray:
        if self.static is not None:
            tf = self.static
            return matrix_from_tq(tf.translation, tf.rotation_xyzw)
        if not self.samples:
            msg = f"no transform {self.parent} <- {child}"
            raise TransformLookupError(msg)
        if stamp_ns == 0:
            tf = self.samples[-1]
            return matrix_from_tq(tf.translation, tf.rotation_xyzw)
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            tf = self.samples[i]
            return matrix_from_tq(tf.translation, tf.rotation_xyzw)
        if i == 0 or i == len(self.stamps):
            nearest = self.samples[0] if i == 0 else self.samples[-1]
            if abs(nearest.stamp_ns - stamp_ns) <= tolerance_ns:
                return matrix_from_tq(nearest.translation, nearest.rotation_xyzw)
            msg = (
                f"stamp {stamp_ns} outside the recorded range [{self.stamps[0]}, "
                f"{self.stamps[-1]}] of {self.parent} <- {child} (extrapolation)"
            )
            raise TransformLookupError(msg)
        before, after = self.samples[i - 1], self.samples[i]
        ratio = (stamp_ns - before.stamp_ns) / (after.stamp_ns - before.stamp_ns)
        t0 = np.asarray(before.translation, dtype=np.float64)
        t1 = np.asarray(after.translation, dtype=np.float64)
        q = slerp(
            np.asarray(before.rotation_xyzw, dtype=np.float64),
            np.asarray(after.rotation_xyzw, dtype=np.float64),
            ratio,
        )
        return matrix_from_tq(t0 + ratio * (t1 - t0), q)


class TfBuffer:
    """Transforms of one recording, looked up as ``target_from_source`` at a stamp."""

    def __init__(
        self,
        transforms: Iterable[Transform] = (),
        static_transforms: Iterable[Transform] = (),
        *,
        tolerance_ns: int = 0,
    ) -> None:
        if tolerance_ns < 0:
            msg = f"tolerance_ns must be >= 0, got {tolerance_ns}"
            raise ValueError(msg)
        self._edges: dict[str, _Edge] = {}
        self.tolerance_ns = tolerance_ns
        for tf in static_transforms:
            self.add(tf, static=True)
        for tf in transforms:
            self.add(tf)

    def add(self, transform: Transform, *, static: bool = False) -> None:
        """Add one ``parent_from_child`` transform; a frame has one parent (a tree, as tf2)."""
        parent, child = _strip(transform.parent), _strip(transform.child)
        if parent == child:
            msg = f"transform from {child!r} to itself"
            raise ValueError(msg)
        edge = self._edges.get(child)
        if edge is None:
            edge = self._edges[child] = _Edge(parent=parent)
        elif edge.parent != parent:
            msg = f"frame {child!r} has two parents: {edge.parent!r} and {parent!r}"
            raise ValueError(msg)
        edge.add(transform, static=static)

    @property
    def frames(self) -> set[str]:
        """Every frame that appears as a parent or a child."""
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        seen = {frame}
        while chain[-1] in self._edges:
            parent = self._edges[chain[-1]].parent
            if parent in seen:
                msg = f"TF cycle through {parent!r}"
                raise TransformLookupError(msg)
            chain.append(parent)
            seen.add(parent)
        return chain

    def _root_from(self, chain: list[str], stamp_ns: int) -> FloatArray:
        """``chain[-1]_from_chain[0]`` composed along the chain."""
        m: FloatArray | None = None
        for child in reversed(chain[:-1]):
            edge = self._edges[child].matrix(stamp_ns, child, self.tolerance_ns)
            m = edge if m is None else matmul(m, edge)
        return np.eye(4, dtype=np.float64) if m is None else m

    def lookup(self, target: str, source: str, stamp_ns: int) -> FloatArray:
        """4 x 4 ``target_from_source`` at ``stamp_ns`` (0 = latest)."""
        target, source = _strip(target), _strip(source)
        known = self.frames
        for frame in (target, source):
            if frame not in known:
                msg = f"unknown frame {frame!r}; known: {', '.join(sorted(known)) or 'none'}"
                raise TransformLookupError(msg)
        if target == source:
            return np.eye(4, dtype=np.float64)
        up_source = self._chain(source)
        up_target = self._chain(target)
        common = next((f for f in up_source if f in set(up_target)), None)
        if common is None:
            msg = f"frames {target!r} and {source!r} are not connected"
            raise TransformLookupError(msg)
        source_part = up_source[: up_source.index(common) + 1]
        target_part = up_target[: up_target.index(common) + 1]
        # Single hops return the edge matrix itself so replay sees the recorded bits.
        if len(target_part) == 1:
            return self._root_from(source_part, stamp_ns)
        if len(source_part) == 1:
            return invert(self._root_from(target_part, stamp_ns))
        return matmul(
            invert(self._root_from(target_part, stamp_ns)), self._root_from(source_part, stamp_ns)
        )


__all__ = ["TfBuffer", "TransformLookupError", "slerp"]
