"""``dmpc experiment NAME``: batch experiments that write tables and plots under results/."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="run a batch experiment (tables + plots under results/)")
    esub = p.add_subparsers(dest="experiment", required=True, metavar="NAME")
    from cosim.experiments import codec_table, compare, embedded, final_cost, network, terminal_cdf, wifi_validation

    for experiment in (codec_table, compare, network, final_cost, terminal_cdf, embedded, wifi_validation):
        experiment.register(esub)
