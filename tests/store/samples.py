"""Small recording files with known content, written for the store and API tests."""

import io
import zipfile
from pathlib import Path

import numpy as np
import pyedflib

PARADIGMA_IMU = (
    Path(__file__).resolve().parents[1] / "data" / "paradigma_ppp" / "1.prepared_data" / "imu"
)
G = 9.80665  # m/s² per g


def sine_csv(
    *,
    freq_hz: float = 5.0,
    amplitude_g: float = 0.1,
    fs_hz: float = 100.0,
    duration_s: float = 20.0,
    time_column: bool = True,
    seed: int = 0,
) -> bytes:
    """A 3-axis accelerometer CSV: ``amplitude_g`` sine at ``freq_hz`` on acc_x, gravity on acc_z.

    A little seeded noise keeps the spectrum's floor finite (the tremor SNR is then ~60 dB).
    """
    rng = np.random.default_rng(seed)
    n = round(duration_s * fs_hz)
    t = np.arange(n) / fs_hz
    x = amplitude_g * np.sin(2 * np.pi * freq_hz * t) + 1e-4 * rng.standard_normal(n)
    y = 1e-4 * rng.standard_normal(n)
    z = 1.0 + 1e-4 * rng.standard_normal(n)
    header = ("time_s," if time_column else "") + "acc_x[g],acc_y[g],acc_z[g]"
    rows = [header]
    for i in range(n):
        prefix = f"{t[i]:.4f}," if time_column else ""
        rows.append(f"{prefix}{x[i]:.6f},{y[i]:.6f},{z[i]:.6f}")
    return ("\n".join(rows) + "\n").encode()


def pyedflib_edf(
    path: Path,
    *,
    freq_hz: float = 6.0,
    amplitude_deg_s: float = 30.0,
    fs_hz: int = 200,
    duration_s: int = 30,
    seed: int = 1,
) -> Path:
    """An EDF+ file written with pyedflib directly: gyro_x/gyro_y (deg/s), a sine on gyro_x."""
    rng = np.random.default_rng(seed)
    n = fs_hz * duration_s
    t = np.arange(n) / fs_hz
    gx = amplitude_deg_s * np.sin(2 * np.pi * freq_hz * t) + 0.05 * rng.standard_normal(n)
    gy = 0.05 * rng.standard_normal(n)
    headers: list[dict[str, str | int | float | None]] = []
    for name in ("gyro_x", "gyro_y"):
        headers.append(
            {
                "label": name,
                "dimension": "deg/s",
                "sample_frequency": fs_hz,
                "physical_min": -500.0,
                "physical_max": 500.0,
                "digital_min": -32768,
                "digital_max": 32767,
                "transducer": "IMU gyroscope",
                "prefilter": "",
            }
        )
    writer = pyedflib.EdfWriter(str(path), 2, file_type=pyedflib.FILETYPE_EDFPLUS)
    try:
        writer.setSignalHeaders(headers)
        writer.writeSamples([gx, gy])
    finally:
        writer.close()
    return path


def paradigma_zip() -> bytes:
    """The ParaDigMa prepared IMU recording (TSDF) as a zip of its three files."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as archive:
        for name in ("imu_meta.json", "imu_time.bin", "imu_values.bin"):
            archive.write(PARADIGMA_IMU / name, arcname=name)
    return buf.getvalue()
