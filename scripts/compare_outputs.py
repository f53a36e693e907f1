"""Compare two main-job output folders: the same results, byte for byte, but for provenance.

Usage: python scripts/compare_outputs.py BEFORE AFTER

BEFORE and AFTER are two ``out/`` folders of ``./scripts/main.sh`` (e.g. of
two commits, each run from a clean clone). Compared, file by file (a file in
one folder only is a difference):

- ``report.md``, every ``metrics.json``, ``departure.json``, the studies'
  ``summary.md`` and ``summary.json``: byte-identical once the identity of
  what produced them is masked: the command line, the git commit, FMU GUIDs and SHA-256
  digests (a pythonfmu FMU's zip differs from build to build, and a native
  FMU's GUID covers its source file list) and absolute paths of FMUs (where
  the checkout was), which no result depends on;
- every CSV of a run: byte-identical; a study's ``runs.csv`` but for its
  ``run_id`` column (a run's id hashes the digests of the FMUs that made it,
  so any rebuilt FMU gives every run a new id: provenance too).

Figures (PNG) are not compared: they are drawn from the CSVs compared above.
Prints one line per difference, the first differing lines of each, and the
count; exits 1 if there is any.
"""

from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
from pathlib import Path

from cosim.layout import DEPARTURE, METRICS, REPORT, RUNS, SUMMARY, SUMMARY_MD

#: Keys of the JSON files whose values say who produced a result, not what it is.
PROVENANCE_KEYS = ("sha256", "guid", "plant_guid", "controller_guid", "git", "commit",
                   "command")
#: The same in text: a commit hash, a GUID, a (shortened) SHA-256, the command line.
_MASKS = (
    (re.compile(r"^(- command: `)[^`]*(`)$", re.MULTILINE), r"\1<command>\2"),
    (re.compile(r"(git commit: `)[0-9a-f]{7,40}(`)"), r"\1<commit>\2"),
    (re.compile(r"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}"), "<guid>"),
    (re.compile(r"(SHA-256 `)[0-9a-f]{8,64}(\.\.\.)?(`)"), r"\1<sha256>\3"),
)
_TEXT = (REPORT, SUMMARY_MD)
_JSON = (METRICS, DEPARTURE, SUMMARY)


def masked_json(value):
    """``value`` with every provenance field replaced by a marker.

    The fields of :data:`PROVENANCE_KEYS`, and absolute paths (where the
    checkout was: a file inside the repository is recorded by its relative path).
    """
    if isinstance(value, dict):
        return {k: "<provenance>" if k in PROVENANCE_KEYS or (
                    k == "path" and isinstance(v, str) and v.startswith("/"))
                else masked_json(v) for k, v in value.items()}
    if isinstance(value, list):
        return [masked_json(v) for v in value]
    return value


def masked_text(text):
    """``text`` with commit hashes, GUIDs and SHA-256 digests replaced by markers."""
    for pattern, marker in _MASKS:
        text = pattern.sub(marker, text)
    return text


def comparable(path):
    """The content of ``path`` as compared, or None for a file that is not compared."""
    if path.name in _TEXT:
        return masked_text(path.read_text(encoding="utf-8")).splitlines()
    if path.name in _JSON:
        data = masked_json(json.loads(path.read_text(encoding="utf-8")))
        return json.dumps(data, indent=1, sort_keys=True).splitlines()
    if path.name == RUNS:
        return [masked_run_id(line) for line in path.read_text(encoding="utf-8").splitlines()]
    if path.suffix == ".csv":
        return path.read_text(encoding="utf-8").splitlines()
    return None


def masked_run_id(line):
    """A line of a study's ``runs.csv`` with its first column, the run's id, masked."""
    first, comma, rest = line.partition(",")
    return f"{'run_id' if first == 'run_id' else '<run_id>'}{comma}{rest}"


def differences(before, after):
    """``[(relative path, lines of difference)]`` between two output folders."""
    before, after = Path(before), Path(after)
    names = sorted({p.relative_to(root) for root in (before, after) for p in root.rglob("*")
                    if p.is_file() and comparable_name(p)})
    out = []
    for name in names:
        a, b = before / name, after / name
        if not a.is_file() or not b.is_file():
            out.append((name, [f"only in {before if a.is_file() else after}"]))
            continue
        x, y = comparable(a), comparable(b)
        if x != y:
            diff = list(difflib.unified_diff(x, y, str(a), str(b), n=0, lineterm=""))
            out.append((name, diff[2:8]))
    return out


def comparable_name(path):
    return path.name in _TEXT or path.name in _JSON or path.suffix == ".csv"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", help="an out/ folder of the main job")
    parser.add_argument("after", help="another out/ folder of the main job")
    args = parser.parse_args(argv)
    for folder in (args.before, args.after):
        if not Path(folder, REPORT).is_file():
            print(f"compare_outputs: {folder} has no report.md: not an output folder of the "
                  f"main job", file=sys.stderr)
            return 2
    found = differences(args.before, args.after)
    compared = sum(1 for p in Path(args.after).rglob("*") if p.is_file() and comparable_name(p))
    for name, lines in found:
        print(f"differs: {name}")
        for line in lines:
            print(f"    {line}")
    print(f"{compared} files compared (reports, metrics, summaries, CSVs), provenance masked: "
          f"{len(found)} differ")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
