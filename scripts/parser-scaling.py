#!/usr/bin/env python3
"""Time each of dmfb's file readers on inputs of 1x, 10x and 100x a base size.

Usage: scripts/parser-scaling.py BINARY [--sizes 1,10,100] [--timeout S]

Writes the inputs to a temporary folder (each in its reader's own format, made here, not
copied from any project), runs `BINARY` on each the way a user would (`profile import`,
`assay import`, `study measurements`) and prints a Markdown table: input, size, exit code and
wall time. A reader that is linear takes about ten times as long at each step; a size limit
shows as an early exit 2. Run it on two builds to compare them (issue 44, section 4).
"""

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time


def purpledrop(n):
    """A 6x6 board with n reservoir-less peripherals (heaters) listed."""
    pins = ",".join("[" + ",".join(str(r * 6 + c) for c in range(6)) + "]" for r in range(6))
    periph = ",".join('{"class": "heater", "id": %d, "origin": [0, 0]}' % i for i in range(n))
    return '{"layout": {"grid": [%s], "peripherals": [%s]}}\n' % (pins, periph)


def puddle_deep(n):
    """A Puddle board nested n flow collections deep (no real file is more than a few)."""
    return "board: " + "[" * n + "a" + "]" * n + "\n"


def opendrop(n):
    """An OpenDrop 6x4 pad table after n comment lines."""
    rows = ",\n".join("{%s}" % ", ".join(str(x * 4 + y) for y in range(4)) for x in range(6))
    pad = "// pad\n" * n
    return (
        pad
        + "#define FluxlPad_width 6\n#define FluxlPad_heigth 4\n"
        + "const byte FluxelID [6][4] PROGMEM = {\n%s\n};\n" % rows
    )


def microdrop(n):
    """A MicroDrop device layer of n rectangles on a square lattice."""
    side = max(1, math.ceil(math.sqrt(n)))
    rects = "".join(
        '<rect id="e%d" x="%d" y="%d" width="9" height="9"/>\n' % (i, (i % side) * 10, (i // side) * 10)
        for i in range(n)
    )
    return (
        '<svg xmlns="http://www.w3.org/2000/svg" '
        'xmlns:inkscape="http://www.inkscape.org/namespaces/inkscape">'
        '<g inkscape:label="Device" inkscape:groupmode="layer">%s</g></svg>\n' % rects
    )


def bioviz(n):
    """An 8x6 BioViz chip followed by a routes section of n lines (an assay run's, skipped)."""
    routes = "".join("%d (1,2) (2,2) (3,2)\n" % (i + 1) for i in range(n))
    return "grid\n(1,1) (8,6)\nend\n\nfluids\n1 sample\nend\n\ndispensers\n1 (1,2) W\nend\n\nroutes\n%send\n" % routes


def mfsim(n):
    """An MFSim graph of n nodes: dispense-to-waste pairs."""
    lines = ["DAGNAME (scaling)"]
    for i in range(n // 2):
        lines.append("NODE (%d, DISPENSE, tris-hcl, 10, s%d)" % (2 * i, i))
        lines.append("NODE (%d, OUTPUT, WASTE, w%d)" % (2 * i + 1, i))
        lines.append("EDGE (%d, %d)" % (2 * i, 2 * i + 1))
    return "\n".join(lines) + "\n"


def measurements(n):
    """n charge-time readings over 100 electrodes."""
    rows = ["row,col,count,charge_time_s"]
    for i in range(n):
        e = i % 100
        rows.append("%d,%d,%d,%.6g" % (e // 10, e % 10, (i // 100) * 10, 0.001 * (1 + (i // 100) * 1e-4)))
    return "\n".join(rows) + "\n"


# (name, generator, base count, file name, how to run it)
READERS = [
    ("PurpleDrop (JSON), peripherals", purpledrop, 100, "board.json", ["profile", "import", "{f}", "--from", "purpledrop"]),
    ("Puddle (YAML), nesting depth", puddle_deep, 1000, "arch.yaml", ["profile", "import", "{f}", "--from", "puddle"]),
    ("OpenDrop (C header), lines", opendrop, 1000, "hardware_def.h", ["profile", "import", "{f}", "--from", "opendrop"]),
    ("MicroDrop (SVG), rectangles", microdrop, 600, "device.svg", ["profile", "import", "{f}", "--from", "microdrop"]),
    ("BioViz, route lines", bioviz, 100, "chip.bio", ["profile", "import", "{f}", "--from", "bioviz"]),
    ("MFSim graph, nodes", mfsim, 80, "assay.txt", ["assay", "import", "{f}", "--profile", "profiles/lab-12x12.toml"]),
    ("measurement CSV, rows", measurements, 10000, "readings.csv", ["study", "measurements", "{f}", "--hold", "0.001"]),
]


def run(binary, args, timeout):
    start = time.monotonic()
    try:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        done = subprocess.run(
            [binary] + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=timeout, cwd=root
        )
        return done.returncode, time.monotonic() - start
    except subprocess.TimeoutExpired:
        return None, time.monotonic() - start


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("binary")
    ap.add_argument("--sizes", default="1,10,100")
    ap.add_argument("--timeout", type=float, default=150.0)
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")]
    print("| input | " + " | ".join("%dx" % s for s in sizes) + " |")
    print("|---|" + "---|" * len(sizes))
    with tempfile.TemporaryDirectory() as d:
        for name, make, base, fname, cmd in READERS:
            cells = []
            for k in sizes:
                n = base * k
                path = os.path.join(d, fname)
                with open(path, "w") as f:
                    f.write(make(n))
                out = os.path.join(d, "out.toml")
                args = [c.replace("{f}", path) for c in cmd]
                if cmd[0] in ("profile", "assay"):
                    args += ["--out", out]
                if cmd[0] == "profile":
                    args += ["--force"]
                code, secs = run(a.binary, args, a.timeout)
                if os.path.exists(out):
                    os.remove(out)
                shown = "timeout" if code is None else "exit %d" % code
                cells.append("%d: %.2f s (%s)" % (n, secs, shown))
            print("| %s | %s |" % (name, " | ".join(cells)))
            sys.stdout.flush()


if __name__ == "__main__":
    main()
