"""Benchmark the stepping paths (numpy, SX VM, generated C): the same as ``mphub bench``.

    python3 benchmarks/bench_c.py [--json] [--repeats 7] [--cars 1000] [--fast-math]
"""
import sys

from mphub_sym.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
