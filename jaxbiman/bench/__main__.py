"""``python -m jaxbiman.bench [--quick] [--json FILE]`` (same as ``jaxbiman bench``)."""

import argparse

import jax

from . import format_table, run_bench

if __name__ == "__main__":  # pragma: no cover
    jax.config.update("jax_enable_x64", True)
    parser = argparse.ArgumentParser(description="jaxbiman benchmarks")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", default=None)
    ns = parser.parse_args()
    print(format_table(run_bench(quick=ns.quick, json_path=ns.json)))
