"""Mesh readers that numpy can do alone, in front of trimesh: the common PLY (binary or ASCII, triangles).

A bake of a 1.3 M-triangle PLY spent about 0.35 s importing trimesh (and with it scipy) and 0.3 s in its
parser, a third of the whole command; numpy reads the same file in a few tens of milliseconds. A reader
returns the file's objects, or ``None`` for a file it does not handle (polygons of four or more corners,
list properties other than the faces', an unknown format), which then goes to trimesh as before: the two
give identical vertices and triangles (tested on every shipped PLY and on every encoding). ``READERS``
maps a file suffix to its reader.
"""

from pathlib import Path

import numpy as np

from .errors import BadInput

PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
             "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
             "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
PLY_ORDER = {"binary_little_endian": "<", "binary_big_endian": ">", "ascii": "<"}
FACE_LISTS = ("vertex_indices", "vertex_index")


class Unhandled(Exception):
    """This reader does not read the file: trimesh should."""


def ply_header(data: bytes):
    """(encoding, [(element, count, [(property, dtype or (count dtype, item dtype))])], body offset)."""
    if not data.startswith(b"ply"):
        raise Unhandled
    lines, offset = [], 0
    while True:  # line by line to the one that is end_header (the words may also appear in a comment)
        newline = data.find(b"\n", offset)
        if newline < 0:
            raise Unhandled
        line, offset = data[offset:newline].strip(), newline + 1
        if line == b"end_header":
            break
        lines.append(line.decode("ascii", "replace"))
    encoding, elements = None, []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2 and words[1] in PLY_ORDER:
            encoding = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 3 and words[1] in PLY_TYPES:
            elements[-1][2].append((words[2], PLY_TYPES[words[1]]))
        elif (words[0] == "property" and elements and len(words) == 5 and words[1] == "list"
              and words[2] in PLY_TYPES and words[3] in PLY_TYPES):
            elements[-1][2].append((words[4], (PLY_TYPES[words[2]], PLY_TYPES[words[3]])))
        else:
            raise Unhandled
    if encoding is None:
        raise Unhandled
    return encoding, elements, offset


def triangle_record(properties, order: str) -> np.dtype:
    """The binary record of a face element whose one list holds three indices (and scalar properties)."""
    fields = []
    for name, kind in properties:
        if isinstance(kind, tuple):
            if name not in FACE_LISTS or any(field[0] == "corners" for field in fields):
                raise Unhandled
            fields += [("count", order + kind[0]), ("corners", order + kind[1], (3,))]
        else:
            fields.append((name, order + kind))
    if not any(field[0] == "corners" for field in fields):
        raise Unhandled
    return np.dtype(fields)


def read_ply(path: Path):
    """The vertices and triangles of a PLY file as one object (``[]`` when it has no faces), or ``None``
    when it is not the common triangle form (trimesh reads it instead)."""
    data = path.read_bytes()
    try:
        columns = ply_columns(path, data)
    except (Unhandled, ValueError, TypeError):  # ValueError, TypeError: record layouts numpy refuses
        return None
    vertex = columns["vertex"]
    if not {"x", "y", "z"} <= set(vertex.dtype.names or ()):
        return None
    vertices = np.stack([vertex[axis].astype(np.float64) for axis in "xyz"], axis=1)
    face = columns.get("face")
    if face is None or not len(face):
        return []
    if np.any(face["count"] != 3):
        return None  # polygons: trimesh triangulates them (and intake counts them)
    return [(path.name, vertices, face["corners"].astype(np.int64))]


def ply_columns(path: Path, data: bytes) -> dict:
    """Each element of a PLY file as a record array (the faces as triangles); ``Unhandled`` for a layout
    this reader leaves to trimesh, ``BadInput`` for a binary file cut short inside a fixed-size element."""
    encoding, elements, offset = ply_header(data)
    if "vertex" not in [element[0] for element in elements]:
        raise Unhandled
    if encoding == "ascii":
        return ascii_columns(path, data[offset:], elements)
    order, columns = PLY_ORDER[encoding], {}
    for name, count, properties in elements:
        if name == "face":
            record = triangle_record(properties, order)
        elif any(isinstance(kind, tuple) for _, kind in properties):
            raise Unhandled  # a list in another element: its records have no fixed size
        else:
            record = np.dtype([(prop, order + kind) for prop, kind in properties])
        if offset + count * record.itemsize > len(data):
            if name == "face":
                raise Unhandled  # polygons of other sizes, or a cut: trimesh tells which
            raise BadInput(f"{path}: cannot read mesh (the file ends inside its {name} element)")
        columns[name] = np.frombuffer(data, record, count, offset)
        offset += count * record.itemsize
    return columns


def ascii_columns(path: Path, body: bytes, elements) -> dict:
    """The elements of an ASCII body whose faces are all triangles, as record arrays of the declared types;
    ``Unhandled`` for anything else (the token count then disagrees with the header), ``BadInput`` for a
    body cut short inside an element of fixed width (one before any list: nothing else can explain it)."""
    try:
        tokens = np.array(body.split(), dtype=np.float64)
    except ValueError:
        raise Unhandled from None
    columns, at = {}, 0
    for name, count, properties in elements:
        if name == "face":
            record = triangle_record(properties, "<")
            width = len(properties) + 3  # the count and three corners in place of the one list
        elif any(isinstance(kind, tuple) for _, kind in properties):
            raise Unhandled
        else:
            record = np.dtype([(prop, "<" + kind) for prop, kind in properties])
            width = len(properties)
        if len(tokens) - at < count * width:
            if name != "face" and "face" not in [element[0] for element in elements[:len(columns)]]:
                raise BadInput(f"{path}: cannot read mesh (the file ends inside its {name} element)")
            raise Unhandled  # fewer values than the header promises after the faces: polygons, or a cut
        rows = tokens[at:at + count * width].reshape(count, width)
        values = np.empty(count, record)
        column = 0
        for field in record.names:
            shape = record[field].shape
            size = int(np.prod(shape)) if shape else 1
            part = rows[:, column:column + size]
            values[field] = part.reshape((count, *shape)) if shape else part[:, 0]
            column += size
        columns[name] = values
        at += count * width
    if at != len(tokens):
        raise Unhandled
    return columns


READERS = {".ply": read_ply}
