"""The paper's parameters and names that kernels, schemas and service share (docs/method.md §5, §8).

One source for the orientation laws, the off-axis angles and the element
radius of Curti et al. (2018); it imports nothing, so every layer may use it.
"""

LAWS = ("on_off", "hankinson", "linear", "spherical")
"""Orientation laws of docs/method.md §5, eqs. (3)-(7)."""

TABLE_LAW = "table"
"""The user-defined law beyond the paper's (docs/guides/constants.md#a-tabulated-law): bond values tabulated on
the folded angles."""

BOND_LAWS = (*LAWS, TABLE_LAW)
"""Every law a spec may name: the paper's four and the table."""

PAPER_ANGLES = (0, 10, 20, 30, 40, 50, 60, 70, 80, 90)
"""Off-axis angles [deg] of the paper's tests, 0 and 90 included (docs/method.md §6)."""

PAPER_RADIUS = 2.381e-4
"""Element radius r [m] of the paper's Table 3."""

PAPER_BOND_MODULI = (1.0e8, 5.0e6, 1.0e6)
"""Bond Young's moduli (E_bi, E_bj, E_bk) [Pa] of the paper's Table 3."""

PAPER_SIZE = 0.01
"""Side of the paper's cubic specimens [m]."""
