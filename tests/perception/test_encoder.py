"""ResNet-18: a converted torchvision state dict gives a hand-written NumPy forward's features."""

import numpy as np
import pytest

from moca_jax.perception import convert
from moca_jax.perception.__main__ import main
from moca_jax.perception.encoder import FrozenEncoder, load_encoder
from moca_jax.perception.resnet import BLOCKS_PER_STAGE, IMAGENET_MEAN, IMAGENET_STD, STAGES, output_grid

WIDTH = 4  # ResNet-18 topology at a tiny width: same keys and code paths, fast


def _make_random_state_dict(width=WIDTH, seed=0):
    """A torchvision-named ResNet-18 state dict (NCHW/OIHW), random but BN-realistic."""
    rng = np.random.default_rng(seed)
    sd = {}

    def conv(name, o, i, k):
        sd[f"{name}.weight"] = (rng.normal(size=(o, i, k, k)) * np.sqrt(2.0 / (i * k * k))).astype(np.float32)

    def bn(name, c):
        sd[f"{name}.weight"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
        sd[f"{name}.bias"] = rng.normal(0, 0.1, c).astype(np.float32)
        sd[f"{name}.running_mean"] = rng.normal(0, 0.1, c).astype(np.float32)
        sd[f"{name}.running_var"] = rng.uniform(0.5, 2.0, c).astype(np.float32)
        sd[f"{name}.num_batches_tracked"] = np.array(7)

    conv("conv1", width, 3, 7)
    bn("bn1", width)
    cin = width
    for i, (stage, _) in enumerate(STAGES):
        c = width * 2 ** i
        for b in range(BLOCKS_PER_STAGE):
            p = f"{stage}.{b}"
            conv(f"{p}.conv1", c, cin if b == 0 else c, 3)
            bn(f"{p}.bn1", c)
            conv(f"{p}.conv2", c, c, 3)
            bn(f"{p}.bn2", c)
            if b == 0 and i > 0:
                conv(f"{p}.downsample.0", c, cin, 1)
                bn(f"{p}.downsample.1", c)
        cin = c
    sd["fc.weight"] = rng.normal(size=(1000, 8 * width)).astype(np.float32)
    sd["fc.bias"] = np.zeros(1000, np.float32)
    return sd


# --- a NumPy reference forward in PyTorch's layout (NCHW), written from the definitions ---------

def _np_conv(x, w, stride, pad):
    x = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    o, i, k, _ = w.shape
    n, _, h, wd = x.shape
    oh, ow = (h - k) // stride + 1, (wd - k) // stride + 1
    out = np.zeros((n, o, oh, ow), np.float64)
    for dy in range(k):
        for dx in range(k):
            patch = x[:, :, dy:dy + stride * oh:stride, dx:dx + stride * ow:stride]
            out += np.einsum("nihw,oi->nohw", patch, w[:, :, dy, dx])
    return out


def _np_bn(x, sd, name):
    g, b, m, v = (sd[f"{name}.{k}"][None, :, None, None] for k in ("weight", "bias", "running_mean", "running_var"))
    return (x - m) / np.sqrt(v + 1e-5) * g + b


def _np_maxpool(x):
    x = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)), constant_values=-np.inf)
    n, c, h, w = x.shape
    oh, ow = (h - 3) // 2 + 1, (w - 3) // 2 + 1
    return np.max([x[:, :, dy:dy + 2 * oh:2, dx:dx + 2 * ow:2] for dy in range(3) for dx in range(3)], axis=0)


def _np_resnet18(images_uint8, sd):
    x = (images_uint8.astype(np.float64) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD
    x = x.transpose(0, 3, 1, 2)
    x = np.maximum(_np_bn(_np_conv(x, sd["conv1.weight"], 2, 3), sd, "bn1"), 0)
    x = _np_maxpool(x)
    for stage, stride in STAGES:
        for b in range(BLOCKS_PER_STAGE):
            p, s = f"{stage}.{b}", (stride if b == 0 else 1)
            y = np.maximum(_np_bn(_np_conv(x, sd[f"{p}.conv1.weight"], s, 1), sd, f"{p}.bn1"), 0)
            y = _np_bn(_np_conv(y, sd[f"{p}.conv2.weight"], 1, 1), sd, f"{p}.bn2")
            if f"{p}.downsample.0.weight" in sd:
                x = _np_bn(_np_conv(x, sd[f"{p}.downsample.0.weight"], s, 0), sd, f"{p}.downsample.1")
            x = np.maximum(x + y, 0)
    return x.transpose(0, 2, 3, 1)  # channels-last, as the project stores features


def test_converted_state_dict_matches_numpy_reference(tmp_path):
    sd = _make_random_state_dict()
    src = tmp_path / "resnet18_torchvision.npz"
    np.savez(src, **sd)
    out = convert.convert_file(src, tmp_path / "encoder.npz")
    images = np.random.default_rng(1).integers(0, 256, (2, 40, 40, 3), dtype=np.uint8)
    want = _np_resnet18(images, sd)

    class P:  # a PerceptionConfig stand-in: only the fields load_encoder reads
        image_size, encoder_weights, feature_batch_size = 40, str(out), 4

    for path in (out, src):  # the converted file, and the state dict read directly
        enc = load_encoder(P, path=path)
        got = enc.encode(images)
        assert got.shape == want.shape == (2, output_grid(40), output_grid(40), 8 * WIDTH)
        np.testing.assert_allclose(got, want, rtol=2e-4, atol=2e-4)


@pytest.mark.parametrize("size", [32, 64, 112, 224])
def test_output_grid_per_input_size(size):
    assert output_grid(size) == {32: 1, 64: 2, 112: 4, 224: 7}[size]


def test_encoder_shapes_resize_and_padding():
    sd = _make_random_state_dict(seed=2)
    variables, width = convert.torchvision_to_flax(sd)
    enc = FrozenEncoder(variables, width=width, image_size=64, batch_size=3)
    frames = np.random.default_rng(0).integers(0, 256, (5, 48, 48, 3), dtype=np.uint8)  # resized up to 64
    out = enc.encode(frames)
    assert out.shape == (5, 2, 2, 8 * WIDTH) and out.dtype == np.float32
    assert np.all(out >= 0)  # post-ReLU
    # chunking and padding do not change a frame's features
    np.testing.assert_allclose(enc.encode(frames[3:4])[0], out[3], rtol=1e-5, atol=1e-5)


def test_bad_state_dicts_are_clear(tmp_path):
    sd = _make_random_state_dict()
    del sd["layer3.1.bn2.running_var"]
    with pytest.raises(convert.WeightsError, match="layer3.1.bn2.running_var"):
        convert.torchvision_to_flax(sd)
    sd = _make_random_state_dict()
    sd["layer2.0.conv1.weight"] = sd["layer2.0.conv1.weight"][:, :, :1, :1]
    with pytest.raises(convert.WeightsError, match="layer2_0/conv1/kernel"):
        convert.torchvision_to_flax(sd)
    with pytest.raises(convert.WeightsError, match="does not exist"):
        convert.read_weights_file(tmp_path / "nope.npz")
    pt = tmp_path / "w.pt"
    pt.write_bytes(b"not really")
    try:  # torch is optional: only where it is absent is the message checked
        import torch  # noqa: F401
    except ImportError:
        with pytest.raises(convert.WeightsError, match="pip install torch"):
            convert.read_weights_file(pt)


def test_cli_conversions(tmp_path, capsys):
    np.savez(tmp_path / "sd.npz", **_make_random_state_dict())
    assert main(["convert-weights", str(tmp_path / "sd.npz"), str(tmp_path / "enc.npz")]) == 0
    variables, meta = convert.load_encoder_variables(tmp_path / "enc.npz")
    assert meta["width"] == WIDTH and meta["format"] == convert.FORMAT
    np.save(tmp_path / "feat.npy", np.zeros((3, 8, 2, 2), np.float32))
    assert main(["convert-feat", str(tmp_path / "feat.npy"), str(tmp_path / "orig.npy"), "--length", "3",
                 "--frame-shape", "8,2,2"]) == 0
    assert np.load(tmp_path / "orig.npy").shape == (3, 2, 2, 8)
    # 3 rows for 2 frames: no known layout (tests/perception/test_convert_feat.py), refused
    assert main(["convert-feat", str(tmp_path / "feat.npy"), str(tmp_path / "x.npy"), "--length", "2",
                 "--frame-shape", "8,2,2"]) == 2
    assert "3 rows for a trajectory of 1 low actions" in capsys.readouterr().err
    assert main(["convert-weights", str(tmp_path / "missing.npz"), str(tmp_path / "x.npz")]) == 2
    assert "does not exist" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--help"])
