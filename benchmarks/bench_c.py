"""Benchmark the stepping paths (numpy, SX VM, generated C): the same as ``mphub bench``.

    python3 benchmarks/bench_c.py [--json] [--repeats 7] [--cars 1000] [--fast-math]
"""
import argparse
import sys

from codegen import bench

if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bench.add_arguments(parser)
    sys.exit(bench.run(parser.parse_args()))
