"""SMPL model files (users' own; never shipped) → capsule bodies through the same fitting path as anny.

Reads ``.npz`` files, or ``.pkl`` files with a restricted unpickler that never imports chumpy (chumpy
arrays become plain NumPy arrays, scipy sparse matrices become dense arrays; nothing else may be loaded).
Fields used: ``v_template`` (V, 3), ``shapedirs`` (V, 3, S), ``J_regressor`` (24, V), ``weights`` (V, 24),
``kintree_table`` (2, 24), ``f`` (F, 3). The hands (SMPL joints 22, 23) are folded into the wrists.

SMPL's frame is Y up, facing +Z, left +X; ours is Z up, facing +X, left +Y: ``(x, y, z) → (z, x, y)``.
"""

from __future__ import annotations

import os
import pickle
import zipfile
from dataclasses import dataclass

import numpy as np

from shapeverse_warp.body.fit import DENSITY_KG_M3, CapsuleFit, batch_from_fits, fit_capsules
from shapeverse_warp.body.skeleton import BODY_COUNT, SMPL_INDEX
from shapeverse_warp.errors import BodyError

SMPL_TO_OURS = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Rotation from SMPL's frame (Y up, facing +Z) to ours (Z up, facing +X)."""

SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)
"""SMPL's 24-joint kinematic tree (``kintree_table[0]``), checked against the file."""


@dataclass
class SmplModel:
    """The arrays of an SMPL model file (SMPL frame, metres)."""

    v_template: np.ndarray
    shapedirs: np.ndarray
    J_regressor: np.ndarray
    weights: np.ndarray
    kintree_table: np.ndarray
    faces: np.ndarray
    path: str = ""

    @property
    def shape_count(self) -> int:
        return self.shapedirs.shape[2]


class _ChumpyArray:
    """Stand-in for chumpy objects in a pickle: keeps their state; ``.x`` is the array."""

    def __setstate__(self, state):
        self.__dict__.update(state if isinstance(state, dict) else {"x": state})

    def to_array(self):
        if "x" not in self.__dict__:
            raise BodyError(f"chumpy object without an array value (keys {sorted(self.__dict__)})")
        return np.asarray(self.__dict__["x"])


class _SparseMatrix:
    """Stand-in for scipy.sparse csc/csr matrices: rebuilt as a dense array."""

    format = "csc"

    def __setstate__(self, state):
        self.__dict__.update(state)

    def to_array(self):
        d = self.__dict__
        shape = tuple(d.get("_shape") or d.get("shape"))
        data, indices, indptr = (np.asarray(d[k]) for k in ("data", "indices", "indptr"))
        out = np.zeros(shape, dtype=np.float64)
        major = shape[1] if self.format == "csc" else shape[0]
        for i in range(major):
            rows = indices[indptr[i] : indptr[i + 1]]
            vals = data[indptr[i] : indptr[i + 1]]
            if self.format == "csc":
                out[rows, i] = vals
            else:
                out[i, rows] = vals
        return out


class _CsrMatrix(_SparseMatrix):
    format = "csr"


class _RestrictedUnpickler(pickle.Unpickler):
    _NUMPY = {"_reconstruct", "scalar", "ndarray", "dtype", "_frombuffer"}

    def find_class(self, module, name):
        if module.startswith("chumpy"):
            return _ChumpyArray
        if module.startswith("scipy.sparse"):
            if name.startswith("csc"):
                return _SparseMatrix
            if name.startswith("csr"):
                return _CsrMatrix
        if module.split(".")[0] == "numpy" and name in self._NUMPY:
            return super().find_class(module, name)
        if (module, name) in {("copy_reg", "_reconstructor"), ("copyreg", "_reconstructor"),
                              ("__builtin__", "object"), ("builtins", "object"),
                              ("_codecs", "encode")}:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def _plain(value):
    if isinstance(value, (_ChumpyArray, _SparseMatrix)):
        return value.to_array()
    return np.asarray(value)


def load_smpl(path: str) -> SmplModel:
    """Read an SMPL model file (.npz or .pkl); BodyError naming the file and field when malformed."""
    if not os.path.exists(path):
        raise BodyError(f"{path}: no such SMPL model file")
    try:
        if path.endswith(".npz"):
            with np.load(path, allow_pickle=False) as data:
                raw = {k: data[k] for k in data.files}
        else:
            with open(path, "rb") as f:
                raw = _RestrictedUnpickler(f, encoding="latin1").load()
    except (OSError, ValueError, pickle.UnpicklingError, EOFError, AttributeError, zipfile.BadZipFile) as exc:
        raise BodyError(f"{path}: not a readable SMPL model file ({exc})") from None
    if not isinstance(raw, dict):
        raise BodyError(f"{path}: expected a dict of arrays, got {type(raw).__name__}")
    fields = {}
    for key in ("v_template", "shapedirs", "J_regressor", "weights", "kintree_table", "f"):
        if key not in raw:
            raise BodyError(f"{path}: field {key!r} is missing")
        fields[key] = _plain(raw[key])
    v = fields["v_template"].astype(np.float64)
    vertex_count = v.shape[0] if v.ndim == 2 else -1
    expect = {
        "v_template": (vertex_count, 3),
        "J_regressor": (24, vertex_count),
        "weights": (vertex_count, 24),
        "kintree_table": (2, 24),
    }
    for key, shape in expect.items():
        if vertex_count < 0 or fields[key].shape != shape:
            raise BodyError(f"{path}: field {key!r} has shape {fields[key].shape}, expected {shape}")
    sd = fields["shapedirs"].astype(np.float64)
    if sd.ndim != 3 or sd.shape[:2] != (vertex_count, 3):
        raise BodyError(f"{path}: field 'shapedirs' has shape {sd.shape}, expected ({vertex_count}, 3, S)")
    parents = fields["kintree_table"][0].astype(np.int64)
    parents[0] = -1
    if tuple(parents.tolist()) != SMPL_PARENTS:
        raise BodyError(f"{path}: field 'kintree_table' is not SMPL's 24-joint tree: {parents.tolist()}")
    return SmplModel(v, sd, fields["J_regressor"].astype(np.float64), fields["weights"].astype(np.float64),
                     fields["kintree_table"], fields["f"].astype(np.int64), path)


def smpl_mesh(model: SmplModel, betas=None) -> dict:
    """Shaped rest mesh in our frame: ``vertices`` (V, 3), ``joints`` (22, 3) canonical, ``vertex_body``."""
    v = model.v_template.copy()
    if betas is not None:
        betas = np.asarray(betas, dtype=np.float64).ravel()
        if betas.size > model.shape_count or not np.all(np.isfinite(betas)):
            raise BodyError(f"betas: {betas.tolist()} (this model has {model.shape_count} shape directions)")
        v = v + model.shapedirs[:, :, : betas.size] @ betas
    joints24 = model.J_regressor @ v
    label24 = np.argmax(model.weights, axis=1)
    label24 = np.where(label24 == 22, 20, np.where(label24 == 23, 21, label24))  # hands → wrists
    smpl_to_body = np.full(24, -1, dtype=np.int64)
    smpl_to_body[SMPL_INDEX] = np.arange(BODY_COUNT)
    return {
        "vertices": v @ SMPL_TO_OURS.T,
        "joints": (joints24 @ SMPL_TO_OURS.T)[SMPL_INDEX],
        "vertex_body": smpl_to_body[label24],
        "faces": model.faces,
    }


def fit_smpl(model: SmplModel | str, betas=None, density: float = DENSITY_KG_M3) -> CapsuleFit:
    """Capsules fitted to an SMPL body (``betas``: SMPL shape coefficients, default the template)."""
    model = load_smpl(model) if isinstance(model, str) else model
    mesh = smpl_mesh(model, betas)
    return fit_capsules(mesh["vertices"], mesh["faces"], mesh["vertex_body"], mesh["joints"], density=density)


def bodies_from_smpl(model: SmplModel | str, betas, names=None, gender="neutral"):
    """A BodyBatch of SMPL bodies, one per row of ``betas`` (N, S): SMPL's own β, not the shape space's."""
    model = load_smpl(model) if isinstance(model, str) else model
    betas = np.atleast_2d(np.asarray(betas, dtype=np.float64))
    fits = [fit_smpl(model, b) for b in betas]
    return batch_from_fits(fits, betas=betas, gender=gender, names=names)
