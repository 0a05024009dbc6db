"""vompc-edu: velocity obstacles inside distributed model predictive formation control.

The package follows the seed paper "Dynamic Obstacles Avoiding Method of Formation
Tracking Control for Amphibious Spherical Robots": each robot solves a convex QP whose
cost tracks a virtual leader in formation (eqs. 4-8) and whose linear constraints keep
its predicted velocity out of every velocity obstacle (eqs. 10-14).
"""

__version__ = "0.1.0"
