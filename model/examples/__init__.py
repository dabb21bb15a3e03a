"""Example import sources shipped with robocal: a UR-type 6-axis arm as a URDF and as a DH table,
and a measurement tool file (``python -m model import``; README, Robot import and export)."""
