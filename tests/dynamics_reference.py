"""An independent implementation of rigid-body dynamics from a DH table, for checking Pinocchio.

No Pinocchio here: forward kinematics by 4×4 DH matrices, M(q) = Σ mᵢ Jvᵢᵀ Jvᵢ + Jωᵢᵀ Rᵢ Iᵢ Rᵢᵀ Jωᵢ
+ diag(armature) with Jacobians from the joint axes, g(q) = −Σ mᵢ Jvᵢᵀ g, and C from the
Christoffel symbols of M by central differences.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _trans(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = [x, y, z]
    return t


class DHReference:
    def __init__(self, path: Path) -> None:
        doc = tomllib.loads(path.read_text())
        self.modified = doc["convention"] == "modified"
        self.g = np.array(doc.get("gravity", [0, 0, -9.81]))
        self.links = doc["link"]
        self.n = len(self.links)

    def _frames(
        self, q: np.ndarray
    ) -> tuple[list[np.ndarray], list[tuple[np.ndarray, np.ndarray]]]:
        """World transforms of link frames i, and (axis, point on axis) of each joint i."""
        t = np.eye(4)
        frames, axes = [], []
        for qi, link in zip(q, self.links, strict=True):
            theta = qi + link.get("theta_offset", 0.0)
            if self.modified:
                t = t @ _rot_x(link["alpha"]) @ _trans(link["a"], 0, 0)
                t = t @ _rot_z(theta) @ _trans(0, 0, link["d"])
                axes.append((t[:3, 2].copy(), t[:3, 3].copy()))
            else:
                axes.append((t[:3, 2].copy(), t[:3, 3].copy()))
                t = t @ _rot_z(theta) @ _trans(0, 0, link["d"])
                t = t @ _trans(link["a"], 0, 0) @ _rot_x(link["alpha"])
            frames.append(t.copy())
        return frames, axes

    def _com_jacobians(self, q: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        frames, axes = self._frames(q)
        out = []
        for i, link in enumerate(self.links):
            com = frames[i][:3, :3] @ np.array(link["com"]) + frames[i][:3, 3]
            jv, jw = np.zeros((3, self.n)), np.zeros((3, self.n))
            for j in range(i + 1):
                axis, point = axes[j]
                jv[:, j] = np.cross(axis, com - point)
                jw[:, j] = axis
            out.append((jv, jw, frames[i][:3, :3]))
        return out

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        m = np.diag([float(link.get("armature", 0.0)) for link in self.links])
        for (jv, jw, rot), link in zip(self._com_jacobians(q), self.links, strict=True):
            ixx, iyy, izz, ixy, iyz, ixz = link["inertia"]
            inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
            m += link["mass"] * jv.T @ jv + jw.T @ rot @ inertia @ rot.T @ jw
        return m

    def gravity(self, q: np.ndarray) -> np.ndarray:
        g = np.zeros(self.n)
        for (jv, _, _), link in zip(self._com_jacobians(q), self.links, strict=True):
            g -= link["mass"] * jv.T @ self.g
        return g

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray, h: float = 1e-6) -> np.ndarray:
        dm = np.zeros((self.n, self.n, self.n))   # dm[k] = ∂M/∂q_k
        for k in range(self.n):
            step = np.zeros(self.n)
            step[k] = h
            dm[k] = (self.mass_matrix(q + step) - self.mass_matrix(q - step)) / (2 * h)
        c = np.zeros((self.n, self.n))
        for i in range(self.n):
            for j in range(self.n):
                c[i, j] = 0.5 * sum((dm[k][i, j] + dm[j][i, k] - dm[i][j, k]) * qd[k]
                                    for k in range(self.n))
        return c
