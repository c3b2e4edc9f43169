#!/usr/bin/env python3
"""Write one OMG IDL file for the project's ROS 2 messages (msgs/msg/*.msg, msgs/std/pkg__Name.msg),
as rosidl does for DDS: each type in module pkg::msg::dds_ as struct Name_, so that a plain DDS
implementation (Cyclone DDS's idlc) gets the type names ROS 2 puts on the wire.

  python3 tests/cyclone/msg2idl.py msgs > qvec_msgs.idl
"""
import pathlib
import re
import sys

PRIMITIVES = {
    "bool": "boolean", "byte": "octet", "char": "uint8", "uint8": "uint8", "int8": "int8",
    "uint16": "uint16", "int16": "int16", "uint32": "uint32", "int32": "int32",
    "uint64": "uint64", "int64": "int64", "float32": "float", "float64": "double", "string": "string",
}


def parse(path):
    fields = []
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line or "=" in line:  # comments, constants (not types on the wire)
            continue
        # A default value after the name ("float64 w 1") does not change the wire type.
        m = re.fullmatch(r"([A-Za-z0-9_/]+)(\[\])?\s+([a-z][a-z0-9_]*)(?:\s+\S.*)?", line)
        if not m:
            sys.exit(f"{path}:{n}: cannot read field {raw!r} (expected 'type name', 'type[] name' or 'type name default')")
        fields.append(m.groups())
    return fields


def idl_type(t, own_pkg):
    if t in PRIMITIVES:
        return PRIMITIVES[t]
    pkg, name = t.split("/") if "/" in t else (own_pkg, t)
    return f"{pkg}::msg::dds_::{name}_"


def main():
    root = pathlib.Path(sys.argv[1])
    msgs = [(p.stem.split("__")[0], p.stem.split("__")[1], p) for p in sorted((root / "std").glob("*__*.msg"))]
    msgs += [("qvec_msgs", p.stem, p) for p in sorted((root / "msg").glob("*.msg"))]
    types = {f"{pkg}/{name}": (pkg, name, parse(p)) for pkg, name, p in msgs}
    out, done = [], set()

    def emit(key):
        if key in done:
            return
        pkg, name, fields = types[key]
        for t, _, _ in fields:  # dependencies first: IDL needs them declared
            dep = t if "/" in t else f"{pkg}/{t}"
            if t not in PRIMITIVES:
                if dep not in types:
                    sys.exit(f"{key}: unknown type {t}")
                emit(dep)
        body = "\n".join(
            f"        {'sequence<' + idl_type(t, pkg) + '>' if arr else idl_type(t, pkg)} {f};" for t, arr, f in fields
        )
        out.append(f"module {pkg} {{ module msg {{ module dds_ {{\n    struct {name}_ {{\n{body}\n    }};\n}}; }}; }};")
        done.add(key)

    for key in types:
        emit(key)
    print("\n".join(out))


if __name__ == "__main__":
    main()
