"""Load a CT volume (paper 2, III.A: "the patient's nasal CT image sequence ... is read in").

Supported: a DICOM series (a folder of slices, pydicom), NIfTI (``.nii``/``.nii.gz``, nibabel) and an
InVesalius project (``.inv3``: a gzip tar holding ``main.plist`` and the raw int16 HU ``matrix.dat``).
Every failure is a :class:`CTLoadError` whose message names the file and the problem.
"""

from __future__ import annotations

import plistlib
import tarfile
from pathlib import Path

import numpy as np

from raess.planning.volume import Volume


class CTLoadError(ValueError):
    """The CT cannot be loaded; the message names the file and the problem."""


def load_ct(path: str | Path) -> Volume:
    """Load a CT from a DICOM folder, a NIfTI file or an InVesalius ``.inv3`` project."""
    p = Path(path)
    if not p.exists():
        raise CTLoadError(f"{p}: no such file or folder")
    if p.is_dir():
        return load_dicom_series(p)
    name = p.name.lower()
    if name.endswith(".inv3"):
        return load_inv3(p)
    if name.endswith((".nii", ".nii.gz")):
        return load_nifti(p)
    if name.endswith(".dcm"):
        return load_dicom_series(p.parent)
    raise CTLoadError(f"{p}: unknown CT format (expected a DICOM folder, .nii/.nii.gz or .inv3)")


# ---- InVesalius ------------------------------------------------------------------------------------------
def load_inv3(path: str | Path) -> Volume:
    """An InVesalius 3 project: ``matrix`` shape listed as (z, y, x), ``spacing`` as (x, y, z), z = 0 at the jaw."""
    p = Path(path)
    try:
        with tarfile.open(p, "r:gz") as tar:
            members = {Path(m.name).name: m for m in tar.getmembers() if m.isfile()}
            if "main.plist" not in members:
                raise CTLoadError(f"{p}: not an InVesalius project (no main.plist in the archive)")
            main = plistlib.loads(_read_member(tar, members["main.plist"], p))
            try:
                matrix = main["matrix"]
                shape = tuple(int(n) for n in matrix["shape"])
                dtype = np.dtype(matrix["dtype"])
                fname = Path(matrix["filename"]).name
                spacing = tuple(float(s) for s in main["spacing"])
            except (KeyError, TypeError, ValueError) as exc:
                raise CTLoadError(f"{p}: main.plist lacks a valid matrix/spacing entry ({exc})") from None
            if len(shape) != 3 or len(spacing) != 3:
                raise CTLoadError(f"{p}: main.plist: expected a 3-D matrix and 3 spacings, got {shape}, {spacing}")
            if fname not in members:
                raise CTLoadError(f"{p}: {fname} (the image matrix) is missing from the archive")
            raw = _read_member(tar, members[fname], p)
    except (tarfile.TarError, EOFError, OSError) as exc:
        raise CTLoadError(f"{p}: cannot read the archive: {exc}") from None
    except plistlib.InvalidFileException as exc:
        raise CTLoadError(f"{p}: main.plist is not a valid property list: {exc}") from None
    n = int(np.prod(shape))
    if len(raw) != n * dtype.itemsize:
        raise CTLoadError(
            f"{p}: {fname} has {len(raw)} bytes, the matrix {shape} of {dtype} needs {n * dtype.itemsize}"
        )
    hu = np.frombuffer(raw, dtype=dtype.newbyteorder("<")).reshape(shape).astype(np.int16, copy=True)
    return Volume(hu=hu, spacing=spacing, origin=(0.0, 0.0, 0.0), source=p)  # type: ignore[arg-type]


def _read_member(tar: tarfile.TarFile, member: tarfile.TarInfo, p: Path) -> bytes:
    f = tar.extractfile(member)
    if f is None:
        raise CTLoadError(f"{p}: cannot read {member.name} from the archive")
    return f.read()


# ---- NIfTI -----------------------------------------------------------------------------------------------
def load_nifti(path: str | Path) -> Volume:
    """NIfTI: data indexed [i, j, k] = (x, y, z); spacing from the voxel sizes, origin from the affine."""
    import nibabel as nib

    p = Path(path)
    try:
        img = nib.load(str(p))
        data = np.asarray(img.dataobj, dtype=np.float32)  # applies scl_slope / scl_inter
    except Exception as exc:  # nibabel raises many types for corrupt files
        raise CTLoadError(f"{p}: cannot read as NIfTI: {exc}") from None
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise CTLoadError(f"{p}: expected a 3-D image, got shape {data.shape}")
    zooms = tuple(float(z) for z in img.header.get_zooms()[:3])
    if not all(np.isfinite(z) and z > 0 for z in zooms):
        raise CTLoadError(f"{p}: invalid voxel sizes {zooms}")
    origin = tuple(float(v) for v in img.affine[:3, 3])
    hu = np.ascontiguousarray(data.transpose(2, 1, 0))
    return Volume(hu=hu, spacing=zooms, origin=origin, source=p)  # type: ignore[arg-type]


# ---- DICOM -----------------------------------------------------------------------------------------------
def load_dicom_series(folder: str | Path, *, rel_tol: float = 0.01) -> Volume:
    """A DICOM series: slices ordered by position along the slice normal, HU = slope * value + intercept,
    in-plane spacing from PixelSpacing (row, column) and slice spacing from the positions; missing or uneven
    slices are an error (``rel_tol``: allowed relative deviation of a gap from the median)."""
    import pydicom
    from pydicom.errors import InvalidDicomError

    folder = Path(folder)
    files = sorted(f for f in folder.iterdir() if f.is_file() and not f.name.startswith("."))
    if not files:
        raise CTLoadError(f"{folder}: no files in the DICOM folder")
    slices = []
    for f in files:
        try:
            ds = pydicom.dcmread(f)
        except (InvalidDicomError, OSError, EOFError, ValueError) as exc:
            raise CTLoadError(f"{f}: not a readable DICOM file: {exc}") from None
        if "PixelData" not in ds:
            if "Rows" in ds or "ImagePositionPatient" in ds:
                raise CTLoadError(f"{f}: an image slice without pixel data (truncated file?)")
            continue  # e.g. a DICOMDIR or a structured report in the folder
        for key in ("ImagePositionPatient", "ImageOrientationPatient", "PixelSpacing"):
            if key not in ds:
                raise CTLoadError(f"{f}: the slice lacks {key}")
        slices.append((f, ds))
    if len(slices) < 2:
        raise CTLoadError(f"{folder}: a DICOM series needs at least 2 image slices, found {len(slices)}")
    series = {str(getattr(ds, "SeriesInstanceUID", "")) for _, ds in slices}
    if len(series) > 1:
        raise CTLoadError(f"{folder}: holds {len(series)} DICOM series; give a folder with one")
    ds0 = slices[0][1]
    orient = np.asarray(ds0.ImageOrientationPatient, float)
    normal = np.cross(orient[:3], orient[3:])
    pos = {f: float(np.dot(np.asarray(ds.ImagePositionPatient, float), normal)) for f, ds in slices}
    slices.sort(key=lambda s: pos[s[0]])
    gaps = np.diff([pos[f] for f, _ in slices])
    if np.any(gaps <= 1e-6):
        i = int(np.argmin(gaps))
        raise CTLoadError(f"{slices[i + 1][0]}: has the same slice position as {slices[i][0]} (duplicate slice)")
    dz = float(np.median(gaps))
    bad = np.nonzero(np.abs(gaps - dz) > rel_tol * dz)[0]
    if bad.size:
        i = int(bad[0])
        raise CTLoadError(
            f"{folder}: uneven or missing slices: the gap between {slices[i][0].name} and {slices[i + 1][0].name} "
            f"is {gaps[i]:.3f} mm, the series' spacing is {dz:.3f} mm"
        )
    arrays = []
    rows, cols = int(ds0.Rows), int(ds0.Columns)
    for f, ds in slices:
        if int(ds.Rows) != rows or int(ds.Columns) != cols:
            raise CTLoadError(f"{f}: slice size {ds.Rows}x{ds.Columns} differs from the series' {rows}x{cols}")
        if not np.allclose(np.asarray(ds.ImageOrientationPatient, float), orient, atol=1e-4):
            raise CTLoadError(f"{f}: slice orientation differs from the rest of the series")
        try:
            px = ds.pixel_array.astype(np.float32)
        except Exception as exc:  # pydicom raises several types for truncated or undecodable pixel data
            raise CTLoadError(f"{f}: cannot decode the pixel data: {exc}") from None
        slope = float(getattr(ds, "RescaleSlope", 1.0))
        intercept = float(getattr(ds, "RescaleIntercept", 0.0))
        arrays.append(px * slope + intercept)
    row_mm, col_mm = (float(v) for v in ds0.PixelSpacing)  # PixelSpacing = (row spacing: y, column spacing: x)
    hu = np.ascontiguousarray(np.stack(arrays), dtype=np.float32)
    origin = tuple(float(v) for v in slices[0][1].ImagePositionPatient)
    return Volume(hu=hu, spacing=(col_mm, row_mm, dz), origin=origin, source=folder)  # type: ignore[arg-type]
