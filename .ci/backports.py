#!/usr/bin/env python3
"""An apt source for bookworm-backports made from the machine's own bookworm source.

Usage: backports.py APT_DIR  (e.g. /etc/apt)

Reads APT_DIR/sources.list and APT_DIR/sources.list.d/*.list (one-line format) and
APT_DIR/sources.list.d/*.sources (deb822), finds the first enabled `deb` entry whose suite is
exactly `bookworm`, and prints on stdout the same entry with the suite swapped for
`bookworm-backports` (its mirror, components, options and keyring kept), in the same format:
the first line is the file name to write it to under sources.list.d/, the rest its content.
So CI adds backports through whatever mirror or proxy the machine is set up with, and names no
host itself. Exits 1, printing nothing, when there is no bookworm entry.
"""

import glob
import os
import re
import sys

ONE_LINE = re.compile(r"^\s*deb\s+(\[[^\]]*\]\s+)?(\S+)\s+(\S+)\s+(.+?)\s*$")


def one_line(path):
    try:
        lines = open(path, encoding="utf-8").read().splitlines()
    except OSError:
        return None
    for line in lines:
        m = ONE_LINE.match(line.split("#", 1)[0])
        if m and m.group(3) == "bookworm":
            opts = m.group(1) or ""
            return f"deb {opts}{m.group(2)} bookworm-backports {m.group(4)}\n"
    return None


def deb822(path):
    try:
        text = open(path, encoding="utf-8").read()
    except OSError:
        return None
    for stanza in re.split(r"\n\s*\n", text):
        fields = {}
        for line in stanza.splitlines():
            if line.lstrip().startswith("#") or ":" not in line:
                continue
            k, v = line.split(":", 1)
            fields[k.strip().lower()] = v.strip()
        if fields.get("enabled", "yes").lower() == "no":
            continue
        if "deb" in fields.get("types", "").split() and "bookworm" in fields.get("suites", "").split():
            out = ["Types: deb", f"URIs: {fields['uris']}", "Suites: bookworm-backports"]
            out.append(f"Components: {fields.get('components', 'main')}")
            for k in ("signed-by", "architectures", "trusted"):
                if k in fields:
                    name = "-".join(w.capitalize() for w in k.split("-"))
                    out.append(f"{name}: {fields[k]}")
            return "\n".join(out) + "\n"
    return None


def main():
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    apt = sys.argv[1]
    d = os.path.join(apt, "sources.list.d")
    candidates = [(os.path.join(apt, "sources.list"), one_line)]
    candidates += [(p, one_line) for p in sorted(glob.glob(os.path.join(d, "*.list")))]
    candidates += [(p, deb822) for p in sorted(glob.glob(os.path.join(d, "*.sources")))]
    for path, read in candidates:
        entry = read(path)
        if entry:
            ext = "list" if read is one_line else "sources"
            sys.stdout.write(f"cssc-bookworm-backports.{ext}\n{entry}")
            return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
