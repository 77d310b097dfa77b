"""iiir: inline inspection with an industrial robot.

A digital twin of the experiment of "Inline Inspection with an Industrial
Robot (IIIR) for Mass-Customization Production Line" (scanner, conveyor, 6R
robot, camera) and the paper's methods beside better ones. Millimetres and
seconds everywhere; see ``docs/conventions.md`` for frames and naming.
"""

__version__ = "0.1.0"
