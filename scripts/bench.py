"""Benchmark registry behind scripts/bench.sh.

Each figure is a function ``module:function`` that returns a list of
``(figure, value, unit)`` tuples; they are printed as one JSON line each.
"""
import argparse
import importlib
import json
import sys
from pathlib import Path

# The benchmark modules live in bench/ at the repository root, outside the shipped packages.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))

FIGURES = {
    'graph_lockstep': 'graph_bench:lockstep_figures',
    'graph_realtime': 'graph_bench:realtime_figures',
    'graph_startup': 'graph_bench:startup_figures',
    'graph_codec': 'graph_bench:codec_figures',
    'plant_batch_speedup_vs_lsoda': 'plant_bench:plant_batch_speedup_vs_lsoda',
    'plant_advance_ns_per_period': 'plant_bench:plant_advance_ns_per_period',
    'bag': 'bag_bench:bag_figures',
    'pso_paper_scale_s': 'tuner_bench:pso_paper_scale',
    'pruning_saved_fraction': 'tuner_bench:pruning',
    'flc_eval_ns': 'fis_bench:flc_eval_figures',
    'episode_batch_s': 'tuner_bench:episode_batch',
    'episode_profile': 'episode_profile:profile_figures',
    'dask_local_efficiency': 'dask_bench:dask_local_efficiency',
    'rig_batch': 'rig_bench:batch_figures',
    'rig_realtime': 'rig_bench:realtime_figures',
    'identify': 'identify_bench:identify_figures',
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('names', nargs='*', help='figures to run (default: all)')
    parser.add_argument('--list', action='store_true', help='print the figure names and exit')
    args = parser.parse_args(argv)
    if args.list:
        print('\n'.join(FIGURES))
        return 0
    unknown = [n for n in args.names if n not in FIGURES]
    if unknown:
        parser.error(f'unknown figure(s) {unknown}; known: {sorted(FIGURES)}')
    for name in args.names or list(FIGURES):
        module_name, func_name = FIGURES[name].split(':')
        func = getattr(importlib.import_module(module_name), func_name)
        for figure, value, unit in func():
            print(json.dumps({'figure': figure, 'value': value, 'unit': unit}), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
