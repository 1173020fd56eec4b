"""Regenerate the shipped meshes (gmsh through fem_avalanche.mesh): python meshes/generate.py"""
import os

from fem_avalanche import mesh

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
