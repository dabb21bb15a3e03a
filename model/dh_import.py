r"""A Denavit-Hartenberg table as a joint structure of elementary transforms (SPEC, Robot import).

File: CSV with ``#`` comments and the header ``joint,type,a,alpha,d,theta[,lo,hi][,direction]``,
one row per joint, lengths in mm, angles in deg, ``type`` R or P. Joint i
moves :math:`\theta_i + s_i q_i` (R) or :math:`d_i + s_i q_i` (P).

.. math::
    \text{standard:}\quad A_i = R_z(\theta_i)\,T_z(d_i)\,T_x(a_i)\,R_x(\alpha_i)

    \text{modified (Craig):}\quad A_i = R_x(\alpha_{i-1})\,T_x(a_{i-1})\,R_z(\theta_i)\,T_z(d_i)

(in the modified convention row i holds :math:`\alpha_{i-1}, a_{i-1}` with
:math:`\theta_i, d_i`). The base frame is DH frame 0, the flange frame F is
frame N. Each element records its row's ``joint`` name (``source``).
"""

import csv
import io
import math
from pathlib import Path

from .errors import DataFileError

__all__ = ["DH_CONVENTIONS", "DhRow", "read_dh_table", "dh_chain_elements"]

DH_CONVENTIONS = ("standard", "modified")
_REQUIRED = ("joint", "type", "a", "alpha", "d", "theta")
_OPTIONAL = ("lo", "hi", "direction")


class DhRow:
    """One row: ``joint`` (name), ``type`` (``"R"``/``"P"``), ``a`` [mm], ``alpha`` [deg],
    ``d`` [mm], ``theta`` [deg], ``limits`` (lo, hi) [deg or mm], ``direction`` (+1/-1), ``line``."""

    __slots__ = ("joint", "type", "a", "alpha", "d", "theta", "limits", "direction", "line")

    def __init__(self, joint, type, a, alpha, d, theta, limits, direction, line):
        self.joint, self.type, self.a, self.alpha, self.d, self.theta = joint, type, a, alpha, d, theta
        self.limits, self.direction, self.line = limits, direction, line


def _lines(path):
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as e:
        raise DataFileError(path, f"cannot be read ({getattr(e, 'strerror', None) or e})") from None
    return [(n, line) for n, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]


def read_dh_table(path):
    """Rows of a DH file, checked.

    Raises
    ------
    DataFileError
        Naming the file, line and column: missing or unknown columns, a type
        other than R or P, a number that is not finite, limits reversed or
        missing for a prismatic joint, a direction other than +1/-1, a joint
        name given twice.
    """
    lines = _lines(path)
    if not lines:
        raise DataFileError(path, f"no header; expected {','.join(_REQUIRED)}[,lo,hi][,direction]")
    header_line, header_text = lines[0]
    header = [h.strip() for h in next(csv.reader([header_text]))]
    for h in header:
        if h not in _REQUIRED + _OPTIONAL:
            raise DataFileError(path, f"unknown column {h!r}; expected {','.join(_REQUIRED)}[,lo,hi][,direction]",
                                header_line)
    for h in _REQUIRED:
        if h not in header:
            raise DataFileError(path, f"missing column {h!r}", header_line)
    if ("lo" in header) != ("hi" in header):
        raise DataFileError(path, "columns lo and hi go together", header_line)
    rows, names = [], set()
    for n, text in lines[1:]:
        cells = [c.strip() for c in next(csv.reader(io.StringIO(text)))]
        if len(cells) != len(header):
            raise DataFileError(path, f"expected {len(header)} values ({','.join(header)}), got {len(cells)}", n)
        cell = dict(zip(header, cells))

        def number(column, default=None):
            raw = cell.get(column, "")
            if raw == "" and default is not None:
                return default
            try:
                value = float(raw)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise DataFileError(path, f"column {column}: expected a finite number, got {raw!r}", n)
            return value

        joint = cell["joint"]
        if not joint:
            raise DataFileError(path, "column joint: empty joint name", n)
        if joint in names:
            raise DataFileError(path, f"column joint: joint {joint!r} appears twice", n)
        names.add(joint)
        kind = cell["type"].upper()
        if kind not in ("R", "P"):
            raise DataFileError(path, f"column type: unknown joint type {cell['type']!r}; expected R "
                                      f"(revolute) or P (prismatic)", n)
        a, alpha, d, theta = number("a"), number("alpha"), number("d"), number("theta")
        limits = None
        if "lo" in cell and (cell["lo"] or cell["hi"]):
            limits = (number("lo"), number("hi"))
            if limits[0] >= limits[1]:
                raise DataFileError(path, f"columns lo, hi: lower {limits[0]:g} is not below upper "
                                          f"{limits[1]:g}", n)
        elif kind == "R":
            limits = (-180.0, 180.0)
        else:
            raise DataFileError(path, f"joint {joint!r}: a prismatic joint needs limits lo,hi in mm", n)
        direction = number("direction", 1.0)
        if direction not in (1.0, -1.0):
            raise DataFileError(path, f"column direction: expected +1 or -1, got {cell['direction']!r}", n)
        rows.append(DhRow(joint, kind, a, alpha, d, theta, limits, direction, n))
    if not rows:
        raise DataFileError(path, "no joint rows after the header")
    return rows


def dh_chain_elements(rows, convention="standard"):
    """The robot-file chain (list of element tables) of DH rows, frame 0 to frame N.

    Zero fixed transforms are left out; joint i's element is ``Rz`` (R, value
    theta_i) or ``Tz`` (P, value d_i).
    """
    if convention not in DH_CONVENTIONS:
        raise ValueError(f"convention: expected one of {DH_CONVENTIONS}, got {convention!r}")
    elements = []
    for number, row in enumerate(rows, start=1):
        def fixed(transform, value):
            if value != 0.0:
                elements.append({"T": transform, "value": value, "source": row.joint})

        def joint():
            element = {"T": "Rz" if row.type == "R" else "Tz",
                       "value": row.theta if row.type == "R" else row.d,
                       "joint": number, "limits": list(row.limits), "source": row.joint}
            if element["value"] == 0.0:
                del element["value"]
            if row.direction != 1.0:
                element["direction"] = -1
            elements.append(element)
            if row.type == "R":
                fixed("Tz", row.d)
            else:
                # Rz(theta) Tz(d + q) = Tz(d + q) Rz(theta): the fixed rotation after the joint.
                fixed("Rz", row.theta)

        if convention == "standard":
            joint()
            fixed("Tx", row.a)
            fixed("Rx", row.alpha)
        else:
            fixed("Rx", row.alpha)
            fixed("Tx", row.a)
            joint()
    return elements
