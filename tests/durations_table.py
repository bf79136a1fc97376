"""The time of each test file in a ``make test`` run, from pytest's JUnit XML (build/junit-realtime.xml
for the real-time chain, build/junit.xml for the rest): ``python tests/durations_table.py
[FILE.xml ...]`` prints the Markdown table of docs/testing.md, the 30 longest files and the rest
summed."""

from __future__ import annotations

import collections
import sys
import xml.etree.ElementTree as ET

DEFAULT = ("build/junit-realtime.xml", "build/junit.xml")
TOP = 30


def main(paths: list[str]) -> int:
    per_file: dict[str, list[float]] = collections.defaultdict(list)
    for path in paths:
        for case in ET.parse(path).getroot().iter("testcase"):
            cls = case.get("classname", "")
            per_file[cls.rsplit(".", 1)[-1] + ".py"].append(float(case.get("time", 0.0)))
    rows = sorted(per_file.items(), key=lambda kv: -sum(kv[1]))
    total = sum(sum(v) for v in per_file.values())
    print("| file | tests | seconds | longest test, s |")
    print("| --- | ---: | ---: | ---: |")
    for f, times in rows[:TOP]:
        print(f"| {f} | {len(times)} | {sum(times):.1f} | {max(times):.1f} |")
    rest = rows[TOP:]
    if rest:
        print(f"| the other {len(rest)} files | {sum(len(v) for _, v in rest)} | {sum(sum(v) for _, v in rest):.1f} | |")
    print(f"| all ({len(rows)} files) | {sum(len(v) for v in per_file.values())} | {total:.1f} | |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or list(DEFAULT)))
