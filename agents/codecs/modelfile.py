"""Codec model files: a small ``.npz`` of weights beside a JSON model card.

The card is the file a scenario names (``codec.model``, resolved to a path by the
scenario loader, :func:`cosim.config.model_path`); it says what the arrays
mean (architecture, normalisation, code length), where they came from (data set
hash, seed, losses, versions) and carries a digest of the arrays, so a weights
file that does not belong to its card is refused. Reading needs numpy and json
only: robots run the codecs without torch.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from agents.codecs.base import CodecError

#: version tag of the card layout; bump when a field changes meaning
FORMAT = "dmpc-codec-model/1"


class ModelFileError(CodecError):
    """A model card or weights file is missing, malformed or does not match (names file and field)."""


def weights_digest(arrays: Mapping[str, np.ndarray]) -> str:
    """SHA-256 over the arrays' names, dtypes, shapes and bytes (not the zip container)."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def write_model(card_path: str | Path, card: dict[str, Any], arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``<stem>.npz`` and the card ``<stem>.json`` (both atomically); returns the card path."""
    card_path = Path(card_path).with_suffix(".json")
    card_path.parent.mkdir(parents=True, exist_ok=True)
    weights_path = card_path.with_suffix(".npz")
    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in arrays.items()}
    card = {"format": FORMAT, **card, "weights": weights_path.name,
            "weights_sha256": weights_digest(arrays)}
    tmp = weights_path.with_name(weights_path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, weights_path)
    tmp_card = card_path.with_name(card_path.name + ".tmp")
    tmp_card.write_text(json.dumps(card, indent=2, sort_keys=False) + "\n")
    os.replace(tmp_card, card_path)
    return card_path


def read_model(card_path: Path, kind: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Card and arrays of a model of ``kind`` ('autoencoder', 'pca'); checks format and digest."""
    card_path = Path(card_path)
    if not card_path.is_file():
        raise ModelFileError(f"model card {str(card_path)!r} does not exist")
    try:
        card = json.loads(card_path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ModelFileError(f"{card_path}: not a readable JSON model card ({err})") from None
    if not isinstance(card, dict) or card.get("format") != FORMAT:
        got = card.get("format") if isinstance(card, dict) else type(card).__name__
        raise ModelFileError(f"{card_path}: format is {got!r}, expected {FORMAT!r}")
    if card.get("kind") != kind:
        raise ModelFileError(f"{card_path}: kind is {card.get('kind')!r}, this codec needs {kind!r}")
    weights = card_path.parent / str(card.get("weights", ""))
    if not weights.is_file():
        raise ModelFileError(f"{card_path}: weights file {str(weights)!r} named by the card does not exist")
    try:
        with np.load(weights, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise ModelFileError(f"{weights}: not a readable .npz weights file ({err})") from None
    digest = weights_digest(arrays)
    if digest != card.get("weights_sha256"):
        raise ModelFileError(
            f"{weights}: arrays do not match the card {card_path.name} "
            f"(sha256 {digest[:12]}… vs card {str(card.get('weights_sha256'))[:12]}…)"
        )
    return card, arrays


def field(card: Mapping[str, Any], dotted: str, path: Path) -> Any:
    """A required card entry, or :class:`ModelFileError` naming file and field."""
    node: Any = card
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ModelFileError(f"{path}: card has no field {dotted!r}")
        node = node[part]
    return node


def check_bounds(card: Mapping[str, Any], path: Path, lower: np.ndarray, upper: np.ndarray) -> None:
    """The card's normalisation bounds must be the scenario's input bounds (the data's range)."""
    lo = np.asarray(field(card, "normalisation.lower", path), dtype=float)
    hi = np.asarray(field(card, "normalisation.upper", path), dtype=float)
    if lo.shape != (2,) or hi.shape != (2,):
        raise ModelFileError(f"{path}: normalisation.lower/upper must be [v, omega] pairs")
    if not (np.allclose(lo, lower, rtol=1e-9, atol=0) and np.allclose(hi, upper, rtol=1e-9, atol=0)):
        raise ModelFileError(
            f"{path}: trained for input bounds v∈[{lo[0]:g}, {hi[0]:g}], ω∈[{lo[1]:g}, {hi[1]:g}] "
            f"but the scenario has v∈[{lower[0]:g}, {upper[0]:g}], ω∈[{lower[1]:g}, {upper[1]:g}]; "
            "train a model for these bounds"
        )


def bounds_scaling(lower: np.ndarray, upper: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(mid, half) over the flattened (H, 2) layout: x_n = (u - mid) / half maps the box to [-1, 1]."""
    mid = np.tile((np.asarray(upper) + np.asarray(lower)) / 2.0, horizon)
    half = np.tile((np.asarray(upper) - np.asarray(lower)) / 2.0, horizon)
    return mid, half
