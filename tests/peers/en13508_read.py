#!/usr/bin/env python3
"""An independent reader of the EN 13508-2 data transfer text, written from the standard's
field list (file header #A1..#A6, section header codes AAA.., observation columns I, J, A-H,
K, L, M, N), sharing no code with pipescout's writer.

    en13508_read.py FILE

Prints the file as JSON: {"header": {...}, "sections": [{"header": {code: value},
"observations": [{column name: value}]}]}. Exits 1 with a message naming the line on any
malformed input.
"""
import csv
import io
import json
import sys

# The file header lines (EN 13508-2, data transfer format).
FILE_HEADER = {
    "A1": "character_set",
    "A2": "language",
    "A3": "separator",
    "A4": "decimal",
    "A5": "quote",
    "A6": "year",
}
# Observation columns.
COLUMNS = {
    "I": "position",
    "J": "continuous",
    "A": "code",
    "B": "characterisation1",
    "C": "characterisation2",
    "D": "quantification1",
    "E": "quantification2",
    "F": "remarks",
    "G": "clock1",
    "H": "clock2",
    "K": "joint",
    "L": "location",
    "M": "photo",
    "N": "video",
}
MAIN_CODE_GROUPS = ("BA", "BB", "BC", "BD")


class Bad(Exception):
    pass


def split(text, sep, quote, lineno):
    rows = list(csv.reader(io.StringIO(text), delimiter=sep, quotechar=quote))
    if len(rows) != 1:
        raise Bad(f"line {lineno}: expected one record")
    return rows[0]


def number(text, decimal, lineno, what):
    try:
        return float(text.replace(decimal, "."))
    except ValueError:
        raise Bad(f"line {lineno}: {what} {text!r} is not a number")


def read(text):
    header, sections = {}, []
    lines = text.split("\n")
    i, section, columns = 0, None, None
    while i < len(lines):
        raw, lineno = lines[i], i + 1
        i += 1
        if raw == "":
            continue
        if raw.startswith("#A"):
            key, _, value = raw[1:].partition("=")
            if key not in FILE_HEADER:
                raise Bad(f"line {lineno}: unknown file header {key}")
            header[FILE_HEADER[key]] = value
            continue
        sep, quote = header.get("separator", ";"), header.get("quote", '"')
        decimal = header.get("decimal", ".")
        if raw.startswith("#B"):
            codes = raw.partition("=")[2].split(sep)
            if i >= len(lines):
                raise Bad(f"line {lineno}: header codes without values")
            values = split(lines[i], sep, quote, lineno + 1)
            i += 1
            if len(values) != len(codes):
                raise Bad(f"line {lineno + 1}: {len(values)} values for {len(codes)} codes")
            section = {"header": dict(zip(codes, values)), "observations": []}
        elif raw.startswith("#C"):
            if section is None:
                raise Bad(f"line {lineno}: #C before any #B")
            columns = raw.partition("=")[2].split(sep)
            unknown = [c for c in columns if c not in COLUMNS]
            if unknown:
                raise Bad(f"line {lineno}: unknown columns {unknown}")
        elif raw == "#Z":
            if section is None:
                raise Bad(f"line {lineno}: #Z without a section")
            sections.append(section)
            section, columns = None, None
        elif raw.startswith("#"):
            raise Bad(f"line {lineno}: unknown block {raw[:3]}")
        else:
            if columns is None:
                raise Bad(f"line {lineno}: observation row outside a #C block")
            values = split(raw, sep, quote, lineno)
            if len(values) != len(columns):
                raise Bad(f"line {lineno}: {len(values)} fields for {len(columns)} columns")
            obs = {COLUMNS[c]: v for c, v in zip(columns, values)}
            obs["position"] = number(obs["position"], decimal, lineno, "position")
            code = obs["code"]
            if len(code) != 3 or not code.startswith(MAIN_CODE_GROUPS):
                raise Bad(f"line {lineno}: {code!r} is not an EN 13508-2 main code")
            for clock in ("clock1", "clock2"):
                if obs.get(clock) and not 1 <= int(obs[clock]) <= 12:
                    raise Bad(f"line {lineno}: {clock} {obs[clock]} is not 1..12")
            section["observations"].append(obs)
    if section is not None:
        raise Bad("the last section has no #Z")
    return {"header": header, "sections": sections}


def main(argv):
    with open(argv[1], encoding="utf-8") as f:
        text = f.read()
    try:
        print(json.dumps(read(text), indent=1))
    except Bad as e:
        print(f"{argv[1]}: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
