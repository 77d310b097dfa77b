"""The part library: CSG-built meshes with their inspection specs (target, normal, stand-off).

:mod:`~iiir.parts.library` loads a part and its stable resting poses;
:mod:`~iiir.parts.shapes` builds the bundled meshes (``python -m iiir.parts.shapes``).
"""
