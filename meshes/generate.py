"""Regenerate the shipped meshes (gmsh through fem_avalanche): python meshes/generate.py

The chute library (fem_avalanche/chutes.py) at element size 1.5, refined to 0.5 near
obstacles; change a dimension with ``fem-avalanche mesh NAME --size S --set L=200 --out F.msh``.
"""
import os

from fem_avalanche.meshing import chutes
from fem_avalanche.meshing import domain as mesh

HERE = os.path.dirname(os.path.abspath(__file__))

if __name__ == "__main__":
    # A small straight chute: inflow at x = 0, outflow at x = 40, walls at y = 0 and y = 10.
    d = mesh.gmsh_rectangle(40.0, 10.0, 1.0, path=os.path.join(HERE, "chute_small.msh"),
                            left="inflow", right="outflow", bottom="wall", top="wall")
    print(d.describe())
    # A strip periodic in x with walls in y (walls and periodicity together).
    d = mesh.gmsh_rectangle(40.0, 10.0, 1.0, path=os.path.join(HERE, "strip_walled.msh"),
                            bottom="wall", top="wall")
    print(d.describe())
    for name in chutes.CHUTES:
        print(chutes.build(name, 1.5, path=os.path.join(HERE, f"chute_{name}.msh")).describe())
