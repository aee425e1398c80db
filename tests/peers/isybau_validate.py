#!/usr/bin/env python3
"""Validate XML files against an XSD with xmlschema (PyPI), a parser nobody here wrote.

    isybau_validate.py SCHEMA.xsd FILE.xml [FILE.xml ...]

Prints one line per file, `FILE: N errors`, then the first errors; exits 0 when every file
validates, 1 when any does not, 3 when xmlschema is not installed (the test then skips).
"""
import sys

try:
    import xmlschema
except ImportError:
    print("xmlschema is not installed (pip install xmlschema)", file=sys.stderr)
    sys.exit(3)


def main(argv):
    schema = xmlschema.XMLSchema(argv[1])
    bad = 0
    for path in argv[2:]:
        errors = list(schema.iter_errors(path))
        print(f"{path}: {len(errors)} errors")
        for e in errors[:10]:
            print(f"  {e.path}: {e.reason}")
        bad += bool(errors)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
