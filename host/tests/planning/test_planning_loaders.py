"""CT loaders: DICOM series (pydicom), NIfTI (nibabel), InVesalius .inv3; corrupt inputs fail clearly."""

from __future__ import annotations

import gzip
from pathlib import Path

import nibabel as nib
import numpy as np
import pytest
from ct_samples import write_dicom_series, write_inv3
from raess.planning.loaders import CTLoadError, load_ct

INV3 = Path("/usr/share/doc/invesalius-examples/examples/Cranium.inv3")


def stored_volume(shape=(6, 5, 7)) -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.integers(0, 3000, shape).astype(np.uint16)


@pytest.mark.timeout(30)
def test_dicom_series_shuffled_with_rescale(tmp_path: Path) -> None:
    stored = stored_volume()
    # file names in an order unrelated to the slice positions
    names = [f"IM{n:02d}.dcm" for n in np.random.default_rng(1).permutation(len(stored))]
    write_dicom_series(tmp_path, stored, (0.5, 0.8, 1.25), slope=2.0, intercept=-1024.0, names=names)
    v = load_ct(tmp_path)
    assert v.hu.shape == stored.shape
    np.testing.assert_allclose(v.hu, stored * 2.0 - 1024.0)
    assert v.spacing == pytest.approx((0.5, 0.8, 1.25))
    assert v.origin == pytest.approx((-5.0, 7.0, 10.0))


@pytest.mark.timeout(30)
def test_dicom_missing_slice_is_named(tmp_path: Path) -> None:
    files = write_dicom_series(tmp_path, stored_volume(), (1.0, 1.0, 2.0), 1.0, 0.0)
    files[3].unlink()
    with pytest.raises(CTLoadError, match=r"uneven or missing slices: the gap between slice002.dcm and slice004.dcm"):
        load_ct(tmp_path)


@pytest.mark.timeout(30)
def test_dicom_uneven_and_duplicate_slices(tmp_path: Path) -> None:
    write_dicom_series(tmp_path / "a", stored_volume(), (1, 1, 1), 1, 0, z_positions=[0, 1, 2, 3.5, 4.5, 5.5])
    with pytest.raises(CTLoadError, match="uneven or missing"):
        load_ct(tmp_path / "a")
    write_dicom_series(tmp_path / "b", stored_volume(), (1, 1, 1), 1, 0, z_positions=[0, 1, 2, 2, 3, 4])
    with pytest.raises(CTLoadError, match="duplicate slice"):
        load_ct(tmp_path / "b")


@pytest.mark.timeout(30)
def test_corrupt_dicom_file_is_named(tmp_path: Path) -> None:
    files = write_dicom_series(tmp_path, stored_volume(), (1.0, 1.0, 2.0), 1.0, 0.0)
    files[2].write_bytes(b"this is not DICOM at all")
    with pytest.raises(CTLoadError, match=r"slice002\.dcm: not a readable DICOM file"):
        load_ct(tmp_path)
    files[2].write_bytes(files[1].read_bytes()[:600])  # truncated
    with pytest.raises(CTLoadError, match=r"slice002\.dcm"):
        load_ct(tmp_path)


@pytest.mark.timeout(30)
def test_nifti_axes_and_spacing(tmp_path: Path) -> None:
    data_xyz = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)
    affine = np.diag([0.7, 0.9, 2.0, 1.0])
    affine[:3, 3] = (1.0, 2.0, 3.0)
    f = tmp_path / "ct.nii.gz"
    nib.save(nib.Nifti1Image(data_xyz, affine), f)
    v = load_ct(f)
    assert v.shape_xyz == (4, 5, 6) and v.hu.shape == (6, 5, 4)
    assert v.hu[5, 4, 3] == data_xyz[3, 4, 5]
    assert v.spacing == pytest.approx((0.7, 0.9, 2.0)) and v.origin == pytest.approx((1.0, 2.0, 3.0))
    bad = tmp_path / "bad.nii.gz"
    bad.write_bytes(gzip.compress(b"\0" * 100))
    with pytest.raises(CTLoadError, match=r"bad\.nii\.gz: cannot read as NIfTI"):
        load_ct(bad)


@pytest.mark.timeout(30)
def test_inv3_axis_order(tmp_path: Path) -> None:
    hu = np.arange(3 * 4 * 5, dtype=np.int16).reshape(3, 4, 5) - 1000  # listed as (z, y, x)
    v = load_ct(write_inv3(tmp_path / "p.inv3", hu, (0.5, 0.6, 2.5)))  # spacing listed as (x, y, z)
    assert v.shape_xyz == (5, 4, 3) and v.spacing == (0.5, 0.6, 2.5)
    np.testing.assert_array_equal(v.hu, hu)
    np.testing.assert_allclose(v.voxel_to_mm([4, 3, 2]), [2.0, 1.8, 5.0])


@pytest.mark.timeout(30)
def test_corrupt_inv3_and_unknown_formats(tmp_path: Path) -> None:
    short = write_inv3(tmp_path / "short.inv3", np.zeros((3, 4, 5), np.int16), (1, 1, 1), matrix_bytes=b"\0" * 10)
    with pytest.raises(CTLoadError, match=r"short\.inv3: matrix\.dat has 10 bytes, the matrix \(3, 4, 5\)"):
        load_ct(short)
    junk = tmp_path / "junk.inv3"
    junk.write_bytes(b"not a tar")
    with pytest.raises(CTLoadError, match=r"junk\.inv3: cannot read the archive"):
        load_ct(junk)
    other = tmp_path / "ct.mha"
    other.write_bytes(b"x")
    with pytest.raises(CTLoadError, match=r"ct\.mha: unknown CT format"):
        load_ct(other)
    with pytest.raises(CTLoadError, match="no such file"):
        load_ct(tmp_path / "missing.nii")
    (tmp_path / "empty").mkdir()
    with pytest.raises(CTLoadError, match="no files"):
        load_ct(tmp_path / "empty")


@pytest.mark.timeout(30)
def test_the_invesalius_example_ct() -> None:
    v = load_ct(INV3)
    assert v.hu.shape == (108, 256, 256) and v.hu.dtype == np.int16
    assert v.spacing == pytest.approx((0.9570312, 0.9570312, 1.5))
    assert v.hu.min() == -1024 and v.hu.max() > 2000
    assert v.hu[16, 239, 149] < -900  # the example's start (x, y, z) = (149, 239, 16) is air in front of the nose
