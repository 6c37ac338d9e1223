import pytest
import torch

from hint.injection.adapters.pi05 import GEMMA_LAYERS, SIGLIP_LAYERS
from hint.injection.bias import (
    InjectionLayoutError,
    UnsupportedAttentionError,
    biased_mask,
    check_implementation,
    explicit_layers,
    middle_concentrated,
)


def test_schedules():
    assert explicit_layers([18, 15, 16, 17, 15], 18) == GEMMA_LAYERS
    assert set(middle_concentrated(27)) == set(SIGLIP_LAYERS) - {20}
    assert middle_concentrated(18, dense=4, sparse_every=100) == (9, 10, 11, 12)
    assert middle_concentrated(3, dense=5) == (1, 2, 3)
    with pytest.raises(ValueError, match=r"outside 1\.\.18"):
        explicit_layers([0, 19], 18)


def test_bias_only_on_selected_rows_and_allowed_entries():
    neg = torch.finfo(torch.float32).min
    mask = torch.zeros(2, 1, 3, 4)
    mask[:, :, :, 3] = neg  # key 3 masked
    mask[1, :, 0, :] = neg  # sample 1, row 0 masked entirely
    key_bias = torch.tensor([[1.0, 0.0, 2.0, 5.0], [0.5, 0.5, 0.5, 0.5]])
    rows = torch.tensor([False, True, True])
    out = biased_mask(mask, key_bias, rows, 3, 4)
    assert out.dtype == torch.float32 and out.shape == (2, 1, 3, 4)
    assert torch.equal(out[:, :, 0], mask[:, :, 0])  # unselected row
    assert torch.equal(out[0, 0, 1], torch.tensor([1.0, 0.0, 2.0, neg]))  # masked key untouched
    assert torch.equal(out[1, 0, 2], torch.tensor([0.5, 0.5, 0.5, neg]))


def test_zero_bias_is_exact_and_bool_masks_convert():
    mask = torch.randn(1, 1, 2, 3)
    out = biased_mask(mask, torch.zeros(1, 3), torch.ones(2, dtype=torch.bool), 2, 3)
    assert torch.equal(out, mask)
    allowed = torch.tensor([[[[True, False, True]]]])
    out = biased_mask(allowed, torch.ones(1, 3), torch.ones(1, dtype=torch.bool), 1, 3)
    assert out.tolist() == [[[[1.0, float("-inf"), 1.0]]]]


def test_no_mask_and_causal():
    out = biased_mask(None, torch.ones(1, 3), torch.ones(3, dtype=torch.bool), 3, 3, causal=True)
    assert out[0, 0, 0, 1] == float("-inf") and out[0, 0, 1, 2] == float("-inf")
    assert out[0, 0, 2].tolist() == [1.0, 1.0, 1.0]


def test_layout_and_implementation_errors():
    with pytest.raises(InjectionLayoutError, match="5 keys"):
        biased_mask(None, torch.zeros(1, 4), torch.ones(2, dtype=torch.bool), 2, 5)
    with pytest.raises(InjectionLayoutError, match="expected"):
        biased_mask(
            torch.zeros(1, 1, 2, 4), torch.zeros(1, 5), torch.ones(2, dtype=torch.bool), 2, 5
        )
    for impl in ("flash_attention_2", "flex_attention", "paged_attention"):
        with pytest.raises(UnsupportedAttentionError, match="eager"):
            check_implementation(impl, "test")
    check_implementation("sdpa", "test")
    check_implementation(None, "test")


def test_per_sample_query_rows():
    mask = torch.zeros(2, 1, 3, 2)
    rows = torch.tensor([[True, False, False], [False, False, True]])  # action rows differ
    out = biased_mask(mask, torch.ones(2, 2), rows, 3, 2)
    assert out[0, 0, :, 0].tolist() == [1.0, 0.0, 0.0]
    assert out[1, 0, :, 0].tolist() == [0.0, 0.0, 1.0]
    with pytest.raises(InjectionLayoutError, match=r"\(2, 3\)"):
        biased_mask(mask, torch.ones(2, 2), torch.ones(3, 3, dtype=torch.bool), 3, 2)
