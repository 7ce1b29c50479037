import numpy as np
import pytest

from tremorlab.errors import RecordingError
from tremorlab.recordings import Channel, Recording


def _rec(values: np.ndarray, fs: float = 100.0) -> Recording:
    chans = [Channel.parse("acc_x", "g"), Channel.parse("gyro_z", "deg/s")]
    return Recording.from_display_units(values, fs, chans)


def test_display_units_round_trip_through_si() -> None:
    values = np.array([[1.0, 180.0], [0.5, -90.0]])
    rec = _rec(values)
    assert rec.samples[0, 0] == pytest.approx(9.80665)
    assert rec.samples[0, 1] == pytest.approx(np.pi)
    np.testing.assert_allclose(rec.display_samples(), values)


def test_shape_and_names_are_checked() -> None:
    with pytest.raises(RecordingError, match="expected 2 sample columns .* but found 3"):
        Recording(np.zeros((4, 3)), 100.0, (Channel.parse("a", "g"), Channel.parse("b", "g")))
    with pytest.raises(RecordingError, match="repeated: a"):
        Recording(np.zeros((4, 2)), 100.0, (Channel.parse("a", "g"), Channel.parse("a", "g")))
    with pytest.raises(RecordingError, match="a number of Hz from 0.001 to 1e"):
        _rec(np.zeros((4, 2)), fs=0.0)


def test_check_finite_says_how_many_and_where() -> None:
    values = np.zeros((1000, 2))
    values[250, 1] = np.nan
    values[300, 1] = np.inf
    values[10, 0] = np.nan
    with pytest.raises(RecordingError) as info:
        _rec(values).check_finite()
    msg = str(info.value)
    assert "3 NaN or infinite samples" in msg
    assert "acc_x: 1 (first at sample 10, 0.100 s)" in msg
    assert "gyro_z: 2 (first at sample 250, 2.500 s)" in msg


def test_a_sample_beyond_any_sensor_is_refused_with_where_it_is() -> None:
    # one 1e200 deg/s sample flattened every spectrum of a clear tremor: the report said "no
    # tremor" without a word on why
    values = np.zeros((1000, 2))
    values[400, 1] = 1e200
    values[401, 1] = -3e6  # deg/s: 52,000 rad/s, beyond a gyroscope's 1e4
    values[500, 0] = 5e5  # g: within the accelerometers' 1e7 m/s²
    with pytest.raises(RecordingError) as info:
        _rec(values).check_finite()
    msg = str(info.value)
    assert msg.startswith("the recording has 2 samples beyond any sensor's range")
    assert "gyro_z: 2 (first at sample 400, 4.000 s)" in msg
    assert "no gyroscope reads more than 10000 rad/s" in msg
    values[400:402, 1] = 0.0
    _rec(values).check_finite()
    values[500, 0] = 2e6  # g
    with pytest.raises(RecordingError, match="no accelerometer reads more than 1e[+]07 m/s²"):
        _rec(values).check_finite()
    # a gap (NaN, where it marks one) is no such value
    values[500, 0] = np.nan
    _rec(values).check_finite(missing_ok=True)


def test_raw_counts_are_bounded_only_near_overflow() -> None:
    # a unit that gives no SI scale (a.u., 1): the kind comes from the name, the values are an
    # ADC's counts. A review found a 12-bit EMG (2048), a raw gyroscope and an encoder refused
    chans = [Channel.parse("emg", "a.u."), Channel.parse("gyro_x", "1")]
    values = np.array([[2048.0, 32767.0], [-2048.0, 1e6]])
    Recording.from_display_units(values, 100.0, chans).check_finite()
    assert chans[0].kind == "emg" and chans[0].range_limit_si() == 1e100
    assert Channel.parse("emg", "mV").range_limit_si() == 1e3


def test_beyond_the_range_is_a_gap_where_nan_marks_one() -> None:
    values = np.zeros((1000, 2))
    values[400, 1] = 1e200
    rec = _rec(values)
    rec.check_finite(missing_ok=True)  # (TremorLab's own format: a gap, not a refusal)
    gapped, n = rec.beyond_range_as_missing()
    assert n == 1 and np.isnan(gapped.samples[400, 1]) and np.isfinite(gapped.samples).sum() == 1999
    assert rec.samples[400, 1] > 1e100  # (a copy: the recording itself unchanged)
    clean = _rec(np.zeros((10, 2)))
    assert clean.beyond_range_as_missing()[0] is clean


def test_slice_and_select() -> None:
    rec = _rec(np.arange(2000.0).reshape(1000, 2))
    part = rec.slice_time(1.0, 2.5)
    assert part.n_samples == 150
    assert part.display_samples()[0, 0] == 200.0
    assert rec.select(["gyro_z"]).channel_names == ["gyro_z"]
    with pytest.raises(RecordingError, match="no channel named 'emg'"):
        rec.select(["emg"])
    with pytest.raises(RecordingError, match="holds no samples"):
        rec.slice_time(20.0, 30.0)


def test_channel_counts_names_and_rates_are_bounded() -> None:
    from tremorlab.recordings.model import MAX_CHANNEL_NAME_CHARS, MAX_CHANNELS

    many = tuple(Channel.parse(f"emg{i}", "mV") for i in range(MAX_CHANNELS + 1))
    with pytest.raises(RecordingError, match=f"^a recording holds at most {MAX_CHANNELS} "):
        Recording(np.zeros((2, len(many))), 100.0, many)
    Recording(np.zeros((2, MAX_CHANNELS)), 100.0, many[:MAX_CHANNELS])  # the bound itself
    with pytest.raises(RecordingError, match=f"characters: at most {MAX_CHANNEL_NAME_CHARS}$"):
        Channel.parse("x" * (MAX_CHANNEL_NAME_CHARS + 1), "g")
    with pytest.raises(RecordingError, match="from 0.001 to 1e"):
        _rec(np.zeros((4, 2)), fs=1e-308)
