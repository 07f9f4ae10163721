import torch

from dreamer.world_model import preprocess


def test_preprocess_values_and_channels_last_layout():
    image = torch.randint(0, 256, (2, 3, 3, 64, 64), dtype=torch.uint8)
    image[0, 0, :, 0, 0] = torch.tensor([0, 128, 255], dtype=torch.uint8)
    pixels = preprocess(image)
    assert pixels.dtype == torch.float32 and pixels.shape == image.shape
    torch.testing.assert_close(pixels, image.float() / 255.0 - 0.5)
    torch.testing.assert_close(pixels[0, 0, :, 0, 0], torch.tensor([-0.5, 128 / 255 - 0.5, 0.5]))
    frames = pixels.reshape(-1, 3, 64, 64)  # a view: the frames are stored channels-last
    assert frames.data_ptr() == pixels.data_ptr()
    assert frames.is_contiguous(memory_format=torch.channels_last)
