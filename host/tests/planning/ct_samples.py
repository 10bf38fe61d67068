"""Synthetic CTs for the planning tests: DICOM series, NIfTI, InVesalius projects, and a tube phantom."""

from __future__ import annotations

import io
import plistlib
import tarfile
from pathlib import Path

import numpy as np


def write_dicom_series(
    folder: Path,
    stored: np.ndarray,  # [z, y, x] uint16 stored values
    spacing_xyz: tuple[float, float, float],
    slope: float,
    intercept: float,
    names: list[str] | None = None,
    z_positions: list[float] | None = None,
) -> list[Path]:
    import pydicom
    from pydicom.dataset import FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir(parents=True, exist_ok=True)
    series = generate_uid()
    nz, ny, nx = stored.shape
    zs = z_positions if z_positions is not None else [10.0 + k * spacing_xyz[2] for k in range(nz)]
    files = []
    for k in range(nz):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = pydicom.Dataset()
        ds.file_meta = meta
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID = series
        ds.Modality = "CT"
        ds.Rows, ds.Columns = ny, nx
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.BitsAllocated = ds.BitsStored = 16
        ds.HighBit = 15
        ds.PixelRepresentation = 0
        ds.PixelSpacing = [spacing_xyz[1], spacing_xyz[0]]  # (row = y, column = x)
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [-5.0, 7.0, zs[k]]
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        ds.PixelData = np.ascontiguousarray(stored[k], dtype="<u2").tobytes()
        f = folder / (names[k] if names else f"slice{k:03d}.dcm")
        ds.save_as(f, enforce_file_format=True)
        files.append(f)
    return files


def write_inv3(path: Path, hu: np.ndarray, spacing_xyz: tuple[float, float, float], matrix_bytes: bytes | None = None):
    main = {
        "matrix": {"dtype": "int16", "filename": "matrix.dat", "shape": list(hu.shape)},
        "spacing": list(spacing_xyz),
        "modality": "CT",
    }
    raw = matrix_bytes if matrix_bytes is not None else np.ascontiguousarray(hu, "<i2").tobytes()
    with tarfile.open(path, "w:gz") as tar:
        for name, data in (("tmpx/main.plist", plistlib.dumps(main)), ("tmpx/matrix.dat", raw)):
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
    return path


def tube_phantom(
    shape_zyx=(40, 48, 48), radius_vox: float = 6.0, bend: bool = True
) -> tuple[np.ndarray, tuple[int, int, int], tuple[int, int, int]]:
    """Tissue (+40 HU) with an air tube (-1000 HU) along z that bends in x halfway; start/target (x, y, z)."""
    nz, ny, nx = shape_zyx
    z, y, x = np.mgrid[0:nz, 0:ny, 0:nx]
    cx = np.where(z < nz // 2, nx * 0.35, nx * 0.65) if bend else np.full(z.shape, nx / 2)
    cy = ny / 2
    air = (x - cx) ** 2 + (y - cy) ** 2 <= radius_vox**2
    if bend:  # the connecting crossing at the bend
        air |= (np.abs(z - nz // 2) <= radius_vox * 0.7) & (np.abs(y - cy) <= radius_vox * 0.7)
        air &= (x >= nx * 0.35 - radius_vox) & (x <= nx * 0.65 + radius_vox)
    hu = np.where(air, -1000, 40).astype(np.int16)
    start = (round(float(cx[1, 0, 0])), round(cy), 1)
    target = (round(float(cx[-2, 0, 0])), round(cy), nz - 2)
    return hu, start, target
