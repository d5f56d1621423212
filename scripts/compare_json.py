#!/usr/bin/env python3
"""Compares two JSON reports of the tools as data: the same keys in the same order, the same
strings, and numbers equal once both are rounded to 6 significant digits (what the reports
print). Keys matching --ignore (a regular expression on the key path, e.g. timing fields) are
left out. Exit 0 when equal, 1 with one line per difference otherwise.

  python3 scripts/compare_json.py OLD.json NEW.json [--ignore REGEX] [--max-diffs N]
"""
import argparse
import json
import math
import re
import sys


def rounded(x):
    if isinstance(x, bool) or x is None:
        return x
    if isinstance(x, (int, float)):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        return float("%.6g" % x)
    return x


def walk(old, new, path, ignore, diffs):
    if ignore and ignore.search(path):
        return
    if isinstance(old, dict) and isinstance(new, dict):
        ok, nk = list(old.keys()), list(new.keys())
        if [k for k in ok if not (ignore and ignore.search(path + "/" + k))] != \
           [k for k in nk if not (ignore and ignore.search(path + "/" + k))]:
            diffs.append(f"{path or '/'}: keys differ: {ok} vs {nk}")
        for k in ok:
            if k in new:
                walk(old[k], new[k], path + "/" + k, ignore, diffs)
        return
    if isinstance(old, list) and isinstance(new, list):
        if len(old) != len(new):
            diffs.append(f"{path}: {len(old)} vs {len(new)} elements")
        for i, (a, b) in enumerate(zip(old, new)):
            walk(a, b, f"{path}[{i}]", ignore, diffs)
        return
    if isinstance(old, bool) or isinstance(new, bool) or not isinstance(old, (int, float)) or \
       not isinstance(new, (int, float)):
        if old != new:
            diffs.append(f"{path}: {old!r} vs {new!r}")
        return
    if rounded(old) != rounded(new):
        diffs.append(f"{path}: {old!r} vs {new!r}")


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("old")
    p.add_argument("new")
    p.add_argument("--ignore", default="", help="regular expression on key paths to leave out")
    p.add_argument("--max-diffs", type=int, default=30)
    a = p.parse_args()
    with open(a.old) as f:
        old = json.load(f)
    with open(a.new) as f:
        new = json.load(f)
    diffs = []
    walk(old, new, "", re.compile(a.ignore) if a.ignore else None, diffs)
    for d in diffs[: a.max_diffs]:
        print(d)
    if len(diffs) > a.max_diffs:
        print(f"... {len(diffs) - a.max_diffs} more")
    print(f"{a.old} vs {a.new}: {'equal' if not diffs else str(len(diffs)) + ' difference(s)'}")
    return 0 if not diffs else 1


if __name__ == "__main__":
    sys.exit(main())
