"""An export folder checked as a whole before anything of it runs (``eval`` / ``demo`` / ``play
--policy EXPORT``).

* ``controller.json`` is valid JSON (no number of > 4300 digits, no NaN / inf anywhere: the TG
  box, gains and limits are finite), of this hopftrack's format;
* the folder is self-contained: the ONNX file it names is a plain file name inside the folder
  (no ``/``, no ``..``, no symlink out of it);
* ``actor.onnx`` is the one exported with it (its sha256 equals ``verification.actor_sha256``,
  for exports that record it), a parseable ONNX model whose metadata (written at export: every
  part of controller.json but ``verification``) equals controller.json, so a controller.json
  that hides another config is refused;
* the graph has one input and one output, named and shaped as controller.json says
  (``[batch, observation size]`` -> ``[batch, action size]``, float32).

Each failure is one UsageError line naming the file.
"""

from __future__ import annotations

import hashlib
import json
import math
import os

from hopftrack.errors import UsageError

SPEC_FILE = "controller.json"


def _read_spec(folder: str) -> dict:
    from hopftrack.control.runtime import FORMAT

    path = os.path.join(folder, SPEC_FILE)
    if not os.path.isfile(path):
        raise UsageError(f"{folder!r} has no {SPEC_FILE}; it is not a hopftrack export "
                         "(write one with `hopftrack export --out`)")
    try:
        with open(path, encoding="utf-8") as f:
            spec = json.load(f)
    except (OSError, ValueError, RecursionError) as exc:  # ValueError: bad JSON, bad UTF-8, 4300+ digits
        msg = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise UsageError(f"{path!r} is unreadable or not valid JSON ({msg}); export the policy again") from None
    if not isinstance(spec, dict) or spec.get("format") != FORMAT:
        got = spec.get("format") if isinstance(spec, dict) else type(spec).__name__
        raise UsageError(f"{path!r}: format {got!r}, expected {FORMAT!r}; export the policy again")
    bad = _non_finite(spec)
    if bad is not None:
        raise UsageError(f"{path!r}: {bad} is not a finite number; export the policy again")
    return spec


def _non_finite(tree, path: str = "") -> str | None:
    """The path of the first NaN / inf in a JSON tree (None: all finite)."""
    if isinstance(tree, float) and not math.isfinite(tree):
        return path or "(root)"
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(tree, list) else ()
    for k, v in items:
        found = _non_finite(v, f"{path}.{k}" if path else str(k))
        if found is not None:
            return found
    return None


def _inside(folder: str, name) -> str:
    """The path of file ``name`` of the export, refused unless a plain name inside ``folder``."""
    where = os.path.join(folder, SPEC_FILE)
    if not isinstance(name, str) or not name or name in (".", "..") or "/" in name or os.sep in name \
            or "\0" in name:
        raise UsageError(f"{where!r}: onnx.file {name!r} must be a file name inside the export folder")
    path = os.path.join(folder, name)
    real, root = os.path.realpath(path), os.path.realpath(folder)
    if os.path.dirname(real) != root:
        raise UsageError(f"{where!r}: onnx.file {name!r} leads outside the export folder")
    if not os.path.isfile(path):
        raise UsageError(f"export {folder!r} has no {name}; export the policy again")
    return path


def _dims(value_info) -> list:
    shape = value_info.type.tensor_type.shape
    return [d.dim_value if d.HasField("dim_value") else (d.dim_param or "?") for d in shape.dim]


def check_model(folder: str, spec: dict, model_path: str) -> None:
    """The ONNX file against controller.json: digest, metadata, graph inputs and outputs."""
    import onnx

    where = os.path.join(folder, SPEC_FILE)
    with open(model_path, "rb") as f:
        data = f.read()
    want = (spec.get("verification") or {}).get("actor_sha256")
    if want is not None and hashlib.sha256(data).hexdigest() != want:
        raise UsageError(f"{model_path!r} is not the actor exported with {SPEC_FILE} (its sha256 differs); "
                         "export the policy again")
    try:
        model = onnx.load_from_string(data)
    except Exception as exc:  # noqa: BLE001 - protobuf's DecodeError and friends
        raise UsageError(f"{model_path!r} is not a loadable ONNX model ({type(exc).__name__}); "
                         "export the policy again") from None
    try:
        meta = {p.key: json.loads(p.value) for p in model.metadata_props}
    except ValueError:
        meta = None
    body = {k: v for k, v in spec.items() if k != "verification"}
    if meta is not None and meta and json.dumps(meta, sort_keys=True) != json.dumps(body, sort_keys=True):
        differ = sorted(k for k in set(meta) | set(body) if meta.get(k) != body.get(k))
        raise UsageError(f"{where!r} differs from the metadata written into {os.path.basename(model_path)} at export "
                         f"({', '.join(differ[:3])}); export the policy again")
    if meta is None or not meta:
        raise UsageError(f"{model_path!r} carries no hopftrack metadata; export the policy again")
    io = spec["onnx"]
    obs, act = spec["observation"]["size"], spec["action"]["size"]
    graph_inputs = [i for i in model.graph.input if i.name not in {t.name for t in model.graph.initializer}]
    for kind, values, name, size in (("input", graph_inputs, io.get("input"), obs),
                                     ("output", list(model.graph.output), io.get("output"), act)):
        got = [(v.name, _dims(v)) for v in values]
        if len(got) != 1 or got[0][0] != name or len(got[0][1]) != 2 or got[0][1][1] != size \
                or values[0].type.tensor_type.elem_type != onnx.TensorProto.FLOAT:
            raise UsageError(f"{model_path!r}: the graph's {kind} {got} is not {SPEC_FILE}'s "
                             f"{name!r} float32 [batch, {size}]; export the policy again")


def check_export_folder(folder: str) -> tuple[dict, str]:
    """(controller.json, the ONNX file's path) of an export folder that passed every check."""
    spec = _read_spec(folder)
    where = os.path.join(folder, SPEC_FILE)
    try:
        onnx_part, sizes = spec["onnx"], (spec["observation"]["size"], spec["action"]["size"])
        spec["config"], spec["control"]
    except (KeyError, TypeError) as exc:
        raise UsageError(f"{where!r} lacks {exc}; export the policy again") from None
    if not isinstance(onnx_part, dict) or not all(isinstance(v, int) and not isinstance(v, bool) for v in sizes):
        raise UsageError(f"{where!r}: its onnx part or sizes are malformed; export the policy again")
    model = _inside(folder, onnx_part.get("file"))
    check_model(folder, spec, model)
    return spec, model
