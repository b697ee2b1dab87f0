"""swarmgnc — guidance, navigation and control for teams of quadrotors and ground robots.

Conventions (see docs/conventions.md): world NED, body FRD, SI units, Hamilton quaternions
scalar-first and body-to-world.
"""

__version__ = "0.1.0"
