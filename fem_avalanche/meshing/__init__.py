"""Meshes: ``Domain`` (a mesh with its periodic DOF map and tags), rectangles and mesh files
(``domain``), chute geometries (``chutes``), adaptive refinement (``adapt``), the conservative
transfer between meshes (``transfer``), point location (``locate``) and triangle geometry."""
