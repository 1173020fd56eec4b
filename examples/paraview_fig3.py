"""The paper's Fig. 3 drawn by ParaView: h at three times of a run, side by side, with the edges
of the fluidized layer (the contour A = 0.1; the leading one is the front) in red, one grey scale.

    pvpython examples/paraview_fig3.py RUN_DIR [--times 170,300,500] [--out fig3_paraview.png]

Without a display: ``xvfb-run -a pvpython ...`` (Debian's ParaView renders through X).

RUN_DIR is a run directory (its fields.pvd). Each panel shows the saved frame nearest its time;
the times are printed. The same figure from Python with matplotlib: ``fem-avalanche figure fig3
--run RUN_DIR``.
"""
import argparse
import os
import sys
import xml.etree.ElementTree as ET

from paraview import simple as pv


def frame_times(run_dir):
    root = ET.parse(os.path.join(run_dir, "fields.pvd")).getroot()
    return sorted(float(d.get("timestep")) for d in root.iter("DataSet"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--times", default="170,300,500")
    ap.add_argument("--out", default="fig3_paraview.png")
    ap.add_argument("--threshold", type=float, default=0.1, help="the leading edge: A at this value")
    args = ap.parse_args()
    pvd = os.path.join(args.run_dir, "fields.pvd")
    if not os.path.isfile(pvd):
        sys.exit(f"error: {pvd}: not found (give a run directory)")
    saved = frame_times(args.run_dir)
    wanted = [float(t) for t in args.times.split(",")]
    picked = [min(saved, key=lambda s: abs(s - t)) for t in wanted]

    reader = pv.PVDReader(FileName=pvd)
    reader.UpdatePipelineInformation()
    lo, hi = float("inf"), -float("inf")
    for t in picked:  # one grey scale for the three panels
        reader.UpdatePipeline(t)
        r = reader.PointData["h"].GetRange()
        lo, hi = min(lo, r[0]), max(hi, r[1])

    layout = pv.CreateLayout("Fig. 3")
    views = []
    for i, t in enumerate(picked):
        view = pv.CreateView("RenderView")
        view.ViewTime = t
        view.OrientationAxesVisibility = 0
        view.Background = [0.62, 0.70, 0.78]  # a grey-blue the grey map never takes: what is not domain
        view.UseColorPaletteForBackground = 0
        view.InteractionMode = "2D"
        shown = pv.Show(reader, view)
        pv.ColorBy(shown, ("POINTS", "h"))
        lut = pv.GetColorTransferFunction("h")
        lut.ApplyPreset("Grayscale", True)
        lut.RescaleTransferFunction(lo, hi)
        lut.AutomaticRescaleRangeMode = "Never"
        edge = pv.Contour(Input=reader, ContourBy=["POINTS", "A"], Isosurfaces=[args.threshold])
        line = pv.Show(edge, view)
        pv.ColorBy(line, None)
        line.AmbientColor = line.DiffuseColor = [0.84, 0.15, 0.16]
        line.LineWidth = 2.0
        label = pv.Text(Text=f"t = {t:g}")
        text = pv.Show(label, view)
        text.Color = [0.0, 0.0, 0.0]
        text.WindowLocation = "Upper Center"
        if i == len(picked) - 1:
            shown.SetScalarBarVisibility(view, True)
            bar = pv.GetScalarBar(lut, view)
            bar.Title, bar.ComponentTitle = "h (grains)", ""
            bar.TitleColor = bar.LabelColor = [0.0, 0.0, 0.0]
        view.ResetCamera()
        views.append(view)
    # three panels side by side: split the layout's cell in thirds, then halves of the rest
    cell = layout.SplitHorizontal(0, 1.0 / 3.0)
    layout.AssignView(cell, views[0])
    rest = layout.SplitHorizontal(cell + 1, 0.5)
    layout.AssignView(rest, views[1])
    layout.AssignView(rest + 1, views[2])
    pv.SaveScreenshot(args.out, layout, ImageResolution=[1800, 600])
    print(f"{args.out}: h at t = {', '.join(f'{t:g}' for t in picked)} (asked {args.times})")


if __name__ == "__main__":
    main()
