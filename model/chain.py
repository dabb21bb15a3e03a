"""Serial chains of elementary transforms Tx Ty Tz Rx Ry Rz.

A chain is read left to right, from the robot base frame to the flange frame F:
``T = Tz(675) . Rz(q1) . Tx(350) ...``. A joint element is evaluated at
``value + direction * q_k + dq_k`` (SPEC, units and conventions).
"""

from dataclasses import dataclass

__all__ = ["TRANSFORMS", "ChainElement"]

#: transform name -> (kind, axis index); kind "T" translates [mm], "R" rotates [deg].
TRANSFORMS = {
    "Tx": ("T", 0),
    "Ty": ("T", 1),
    "Tz": ("T", 2),
    "Rx": ("R", 0),
    "Ry": ("R", 1),
    "Rz": ("R", 2),
}


@dataclass(frozen=True)
class ChainElement:
    """One elementary transform of a chain.

    Attributes
    ----------
    transform : str
        One of ``Tx Ty Tz Rx Ry Rz``.
    value : float
        Nominal value [mm or deg]; for a joint, the constant added to the joint value.
    joint : int or None
        1-based joint index when the element is actuated.
    direction : float
        +1 or -1: sign with which the controller's joint value enters.
    limits : tuple (lo, hi) or None
        Joint limits in the controller's convention [deg or mm].
    param : str or None
        Name of the calibration parameter carried by this element (its deviation).
    bounds : tuple (lo, hi) or None
        Bounds on that parameter's deviation [mm or deg].
    source : str or None
        Where the element came from in an imported robot: the URDF joint whose
        ``<origin>`` (or motion) it is part of, or the DH row (SPEC, Robot import).
    """

    transform: str
    value: float = 0.0
    joint: int | None = None
    direction: float = 1.0
    limits: tuple[float, float] | None = None
    param: str | None = None
    bounds: tuple[float, float] | None = None
    source: str | None = None

    @property
    def kind(self):
        """``"T"`` for a translation, ``"R"`` for a rotation."""
        return TRANSFORMS[self.transform][0]

    @property
    def axis(self):
        """Index of the element's axis in its own frame: 0 x, 1 y, 2 z."""
        return TRANSFORMS[self.transform][1]

    @property
    def unit(self):
        """Unit of the element's value and deviation: ``"mm"`` or ``"deg"``."""
        return "mm" if self.kind == "T" else "deg"
