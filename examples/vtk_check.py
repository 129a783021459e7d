"""Reads a run's VTK output with VTK itself and checks it against the Parquet tables.

    python examples/vtk_check.py out/taylor_green [--render out/taylor_green/render.png]

Needs the `vtk` and `pyarrow` wheels (`pip install vtk pyarrow`). For every entry of
`particles.pvd` it opens the `.vtu` file with VTK's XML reader and checks that

- the entry's time equals the snapshot's `time` column and the file's `TimeValue`;
- the points equal `x, y[, z]` and every Parquet column is a point-data array of the same
  name with exactly the same values (nulls as NaN / u64::MAX; `kind` as codes into
  `kind_categories`);

then, with `--render`, draws the last snapshot off-screen (points coloured by speed) and saves
a PNG. Exits non-zero on the first mismatch.
"""

import argparse
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import vtk
from vtk.util.numpy_support import vtk_to_numpy


def fail(msg):
    print(f"FAIL {msg}")
    sys.exit(1)


def read_vtu(path):
    reader = vtk.vtkXMLUnstructuredGridReader()
    reader.SetFileName(str(path))
    reader.Update()
    if reader.GetErrorCode() != 0:
        fail(f"{path}: VTK reader error {reader.GetErrorCode()}")
    grid = reader.GetOutput()
    if grid.GetNumberOfPoints() == 0 and path.stat().st_size > 2000:
        fail(f"{path}: VTK read no points")
    return grid


def check_snapshot(vtu, parquet, time):
    grid = read_vtu(vtu)
    table = pq.read_table(parquet)
    n = table.num_rows
    if grid.GetNumberOfPoints() != n or grid.GetNumberOfCells() != n:
        fail(f"{vtu}: {grid.GetNumberOfPoints()} points, {grid.GetNumberOfCells()} cells, {n} rows")
    t = table.column("time").to_numpy()
    if not (t == time).all():
        fail(f"{vtu}: index time {time!r} != Parquet time {t[0]!r}")
    fd = grid.GetFieldData()
    if vtk_to_numpy(fd.GetArray("TimeValue"))[0] != time:
        fail(f"{vtu}: TimeValue != {time!r}")
    pts = vtk_to_numpy(grid.GetPoints().GetData())
    for k, c in enumerate("xyz"):
        want = table.column(c).to_numpy() if c in table.column_names else np.zeros(n)
        if not np.array_equal(pts[:, k], want):
            fail(f"{vtu}: point coordinate {c} differs from the Parquet column")
    pd = grid.GetPointData()
    checked = 0
    for name in table.column_names:
        if name in ("step", "time"):
            continue
        arr = pd.GetArray(name)
        if arr is None:
            fail(f"{vtu}: no point-data array {name!r}")
        got = vtk_to_numpy(arr)
        col = table.column(name)
        if col.type == "string":
            cats = bytes(vtk_to_numpy(fd.GetArray(f"{name}_categories"))).decode().split("\n")
            values = col.to_pylist()
            decoded = [cats[c] if c < len(cats) else None for c in got]
            if decoded != values:
                fail(f"{vtu}: {name} codes do not decode to the Parquet values")
        elif col.type == "double":
            want = col.to_numpy(zero_copy_only=False).astype(float)
            if not np.array_equal(got, want, equal_nan=True):
                fail(f"{vtu}: {name} differs (max |diff| {np.nanmax(np.abs(got - want))})")
        elif col.type == "uint64":
            want = col.fill_null(np.iinfo(np.uint64).max).to_numpy()
            if not np.array_equal(got, want):
                fail(f"{vtu}: {name} differs")
        else:
            fail(f"{vtu}: unexpected column type {col.type} of {name}")
        checked += 1
    return n, checked, grid


def render(grid, png, size=(900, 760)):
    v = vtk_to_numpy(grid.GetPointData().GetArray("vx"))
    w = vtk_to_numpy(grid.GetPointData().GetArray("vy"))
    speed = vtk.util.numpy_support.numpy_to_vtk(np.hypot(v, w), deep=1)
    speed.SetName("speed")
    grid.GetPointData().AddArray(speed)
    grid.GetPointData().SetActiveScalars("speed")
    mapper = vtk.vtkDataSetMapper()
    mapper.SetInputData(grid)
    mapper.SetScalarModeToUsePointFieldData()
    mapper.SelectColorArray("speed")
    lo, hi = speed.GetRange()
    mapper.SetScalarRange(lo, hi)
    lut = vtk.vtkLookupTable()
    lut.SetHueRange(0.667, 0.0)
    lut.Build()
    mapper.SetLookupTable(lut)
    actor = vtk.vtkActor()
    actor.SetMapper(mapper)
    # Each particle a disc about half a spacing across.
    actor.GetProperty().SetRepresentationToPoints()
    actor.GetProperty().SetPointSize(max(2.0, 0.6 * size[1] / np.sqrt(grid.GetNumberOfPoints())))
    actor.GetProperty().RenderPointsAsSpheresOn()
    bar = vtk.vtkScalarBarActor()
    bar.SetLookupTable(lut)
    bar.SetTitle("speed (m/s)")
    bar.SetNumberOfLabels(5)
    ren = vtk.vtkRenderer()
    ren.AddActor(actor)
    ren.SetViewport(0.0, 0.0, 0.82, 1.0)
    ren.SetBackground(1, 1, 1)
    side = vtk.vtkRenderer()
    side.SetViewport(0.82, 0.0, 1.0, 1.0)
    side.SetBackground(1, 1, 1)
    bar.SetPosition(0.1, 0.1)
    bar.SetWidth(0.6)
    bar.SetHeight(0.8)
    side.AddViewProp(bar)
    bar.GetTitleTextProperty().SetColor(0, 0, 0)
    bar.GetLabelTextProperty().SetColor(0, 0, 0)
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.AddRenderer(side)
    win.SetSize(*size)
    ren.ResetCamera()
    win.Render()
    shot = vtk.vtkWindowToImageFilter()
    shot.SetInput(win)
    shot.Update()
    img = vtk_to_numpy(shot.GetOutput().GetPointData().GetScalars())
    if img.size == 0 or img.std() == 0:
        fail(f"{png}: the render is blank")
    out = vtk.vtkPNGWriter()
    out.SetFileName(str(png))
    out.SetInputConnection(shot.GetOutputPort())
    out.Write()
    return lo, hi


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--render", type=Path)
    args = ap.parse_args()
    pvd = args.run / "particles.pvd"
    if not pvd.exists():
        fail(f"{pvd} does not exist (run the example with --vtk)")
    entries = ET.parse(pvd).getroot().findall("./Collection/DataSet")
    if not entries:
        fail(f"{pvd} lists no snapshot")
    parquet = {p.name.split(".")[0]: p for p in (args.run / "particles").glob("*.parquet")}
    grid = None
    for e in entries:
        vtu = args.run / e.get("file")
        stem = vtu.name.split(".")[0]
        if stem not in parquet:
            fail(f"{vtu}: no Parquet snapshot {stem}")
        n, checked, grid = check_snapshot(vtu, parquet[stem], float(e.get("timestep")))
    if len(entries) != len(parquet):
        fail(f"{len(entries)} VTK snapshots, {len(parquet)} Parquet snapshots")
    print(f"{len(entries)} snapshots: {n} points, {checked} arrays each equal to the Parquet columns")
    if args.render:
        lo, hi = render(grid, args.render)
        print(f"rendered the last snapshot (speed {lo:.3f}-{hi:.3f} m/s) to {args.render}")
    print("OK")


if __name__ == "__main__":
    main()
