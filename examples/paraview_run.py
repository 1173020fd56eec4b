"""Any run drawn by ParaView: h at one time of the run (grey, white = thick), the edge of the
fluidized layer (the contour A = 0.1) in red, on a neutral background that is no colour of the map.

    pvpython examples/paraview_run.py RUN_DIR OUT.png [--time T]     # T: default the last frame

Without a display: ``xvfb-run -a pvpython ...`` (Debian's ParaView renders through X). The frame
drawn is the saved one nearest T; its time is printed. Works for any mesh a run has (rectangles,
chutes with obstacles, adaptive meshes): the picture shows the domain only.
"""
import argparse
import os
import sys
import xml.etree.ElementTree as ET

from paraview import simple as pv

BACKGROUND = [0.62, 0.70, 0.78]  # a grey-blue, outside the grey map: what is not domain


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("out")
    ap.add_argument("--time", type=float, default=None, help="the time drawn (default: the last frame)")
    ap.add_argument("--threshold", type=float, default=0.1, help="the fluidized layer's edge: A at this value")
    args = ap.parse_args()
    pvd = os.path.join(args.run_dir, "fields.pvd")
    if not os.path.isfile(pvd):
        sys.exit(f"error: {pvd}: not found (give a run directory)")
    saved = sorted(float(d.get("timestep")) for d in ET.parse(pvd).getroot().iter("DataSet"))
    if not saved:
        sys.exit(f"error: {pvd} lists no frames")
    t = saved[-1] if args.time is None else min(saved, key=lambda s: abs(s - args.time))

    reader = pv.PVDReader(FileName=pvd)
    reader.UpdatePipeline(t)
    view = pv.CreateView("RenderView")
    view.ViewTime = t
    view.OrientationAxesVisibility = 0
    view.UseColorPaletteForBackground = 0
    view.Background = BACKGROUND
    view.InteractionMode = "2D"
    shown = pv.Show(reader, view)
    pv.ColorBy(shown, ("POINTS", "h"))
    lut = pv.GetColorTransferFunction("h")
    lut.ApplyPreset("Grayscale", True)
    lo, hi = reader.PointData["h"].GetRange()
    lut.RescaleTransferFunction(lo, hi)
    edge = pv.Contour(Input=reader, ContourBy=["POINTS", "A"], Isosurfaces=[args.threshold])
    line = pv.Show(edge, view)
    pv.ColorBy(line, None)
    line.AmbientColor = line.DiffuseColor = [0.84, 0.15, 0.16]
    line.LineWidth = 2.0
    label = pv.Show(pv.Text(Text=f"t = {t:g}"), view)
    label.Color = [0.0, 0.0, 0.0]
    label.WindowLocation = "Upper Center"
    shown.SetScalarBarVisibility(view, True)
    bar = pv.GetScalarBar(lut, view)
    bar.Title, bar.ComponentTitle = "h (grains)", ""
    bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
    bar.Orientation, bar.WindowLocation = "Horizontal", "Lower Center"  # below the domain, not on it
    bar.RangeLabelFormat = bar.LabelFormat = "%.3g"
    x0, x1, y0, y1, _, _ = reader.GetDataInformation().GetBounds()
    width = 1400  # the picture shaped like the domain, with room above and below for the label and the bar
    height = int(min(1400, max(500, 2.0 * width * (y1 - y0) / max(x1 - x0, 1e-12))))
    view.ResetCamera()
    view.CameraParallelProjection = 1
    below = 0.3 * (y1 - y0)  # the domain in the upper part of the picture, the bar under it
    view.CameraFocalPoint = [0.5 * (x0 + x1), 0.5 * (y0 + y1) - below, 0.0]
    view.CameraPosition = [0.5 * (x0 + x1), 0.5 * (y0 + y1) - below, 1.0]
    view.CameraParallelScale = 0.5 * max(2.0 * (y1 - y0), 1.04 * (x1 - x0) * height / width)
    pv.SaveScreenshot(args.out, view, ImageResolution=[width, height])
    print(f"{args.out}: h at t = {t:g}" + ("" if args.time is None else f" (asked {args.time:g})"))


if __name__ == "__main__":
    main()
