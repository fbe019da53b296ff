"""The smallest message that works: ``dmpc codec pick`` over a sweep's table (docs/sweeps.md).

A *message* is what a candidate costs on the wire: codec, model, code length and
dtype (bits for the quantizer), ``payload_bytes_per_message`` bytes. Among the
runs of one network profile and policy, a message qualifies when every one of
its runs completed without error and ended with ``final_cost <= target``; the
pick is the qualifying message with the fewest bytes (ties: the lower worst
final cost).
"""

from __future__ import annotations

from typing import Optional

import pandas as pd

from dmpc.errors import InvalidInput

#: the columns that say what a message is
MESSAGE = ("scenario.codec.name", "scenario.codec.model", "code_length", "scenario.codec.dtype",
           "scenario.codec.bits")


def candidates(table: pd.DataFrame, network: str, policy: str, target: float) -> pd.DataFrame:
    """One row per message seen under ``network`` and ``policy``: bytes, runs, worst final cost, whether it
    meets the target; smallest qualifying first."""
    runs = table[(table["scenario.network.name"] == network) & (table["scenario.policy.name"] == policy)]
    if runs.empty:
        have = sorted(set(zip(table["scenario.network.name"], table["scenario.policy.name"])))
        raise InvalidInput(f"--network {network} --policy {policy}: no runs of the sweep have them "
                           f"(it has: {', '.join(f'{n}/{p}' for n, p in have)})")
    runs = runs[runs["code_length"].notna()] if "code_length" in runs else runs.iloc[:0]
    if runs.empty:
        raise InvalidInput(f"--network {network} --policy {policy}: every run of the sweep failed")
    runs = runs.assign(**{"scenario.codec.bits": runs["scenario.codec.bits"].where(
        runs["scenario.codec.name"] == "quantize")})  # bits mean something only to the quantizer
    ok = runs["complete"].astype(bool) & runs["error"].isna() & (runs["final_cost"].astype(float) <= target)
    groups = runs.assign(ok=ok).groupby(list(MESSAGE), dropna=False, sort=False)
    out = groups.agg(bytes=("payload_bytes_per_message", "max"), runs=("ok", "size"), passed=("ok", "sum"),
                     worst_final_cost=("final_cost", "max")).reset_index()
    if "codec" in runs:  # the sweep's own label of each message, when it has a codec axis
        out["label"] = groups["codec"].first().to_numpy()
    out["meets_target"] = out["passed"] == out["runs"]
    return out.sort_values(["meets_target", "bytes", "worst_final_cost"], ascending=[False, True, True],
                           ignore_index=True)


def pick(table: pd.DataFrame, network: str, policy: str, target: float) -> tuple[Optional[pd.Series], pd.DataFrame]:
    """The smallest qualifying message (None if none qualifies) and every candidate."""
    cands = candidates(table, network, policy, target)
    return (cands.iloc[0] if cands["meets_target"].iloc[0] else None), cands


def describe(message: Optional[pd.Series]) -> str:
    """``codec`` (model) ``length`` x ``dtype`` = bytes, in one line."""
    if message is None:
        return "none meets the target"
    name = message["scenario.codec.name"]
    model = message["scenario.codec.model"]
    card = f" ({str(model).rsplit('/', 1)[-1]})" if isinstance(model, str) else ""
    kind = f"{int(message['scenario.codec.bits'])}-bit" if name == "quantize" else message["scenario.codec.dtype"]
    return f"{name}{card}, {int(message['code_length'])} values x {kind} = {int(message['bytes'])} B"
