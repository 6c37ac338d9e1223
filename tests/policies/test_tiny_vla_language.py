"""tiny_vla's instruction as word-piece tokens (`language_tokens`): the real MiniLM."""

import pytest
import torch
from tiny_vla_helpers import random_batch, small_config

from hint.policies.tiny_vla import TinyVLAPolicy, capture_attention
from hint.policies.tiny_vla.language import count_word_pieces, embed_task_tokens, embed_tasks

BLUE = "Sort the items: fruits go to the blue basket, vegetables go to the red basket."
RED = "Sort the items: fruits go to the red basket, vegetables go to the blue basket."


def test_word_piece_states_keep_the_colour_words_the_pooled_embedding_averages_away():
    pooled = embed_tasks([BLUE, RED])
    assert float(pooled[0] @ pooled[1]) > 0.99  # why one pooled token cannot tell them apart
    n = count_word_pieces(BLUE)
    assert n == count_word_pieces(RED) and n < 32
    tok = embed_task_tokens([BLUE, RED], 32)
    assert tok.shape == (2, 32, 384)
    torch.testing.assert_close(tok[:, :n].norm(dim=-1), torch.ones(2, n))
    assert not tok[:, n:].any()  # zero rows after the last word piece
    cos = (tok[0, :n] * tok[1, :n]).sum(-1)
    assert float(cos.min()) < 0.8  # at the colour words the states differ


def test_an_instruction_longer_than_the_language_tokens_is_refused_not_cut():
    with pytest.raises(ValueError, match="--language-tokens"):
        embed_task_tokens([BLUE], count_word_pieces(BLUE) - 1)


def test_config_checks_language_tokens():
    with pytest.raises(ValueError, match="language_tokens"):
        small_config(language_tokens=-1)
    with pytest.raises(ValueError, match="one or the other"):
        small_config(language_tokens=8, language_norm=True)
    assert small_config().prefix_tokens == 2 and small_config(language_tokens=8).prefix_tokens == 9


def test_the_policy_reads_each_word_piece_as_a_key_and_round_trips(tmp_path):
    torch.manual_seed(0)
    cfg = small_config(language_tokens=24)
    policy = TinyVLAPolicy(cfg).eval()
    batch = random_batch(cfg)
    with capture_attention(policy) as blocks:
        out = policy.predict_action_chunk(batch)
        keys = blocks["policy.1"].weights.shape[-1]
    assert keys == 24 + 1 + 3 * cfg.tokens_per_view + cfg.chunk_size
    # the gradient reaches the language projection through the word-piece tokens
    policy.train()
    loss, _ = policy.forward(batch)
    loss.backward()
    assert policy.model.lang_proj.weight.grad.abs().sum() > 0
    policy.eval()
    # swapping two colour words changes what the policy does with the same images
    swapped = dict(batch, task=[BLUE, RED])
    a = policy.predict_action_chunk(dict(batch, task=[BLUE, BLUE]))
    b = policy.predict_action_chunk(swapped)
    assert torch.equal(a[0], b[0]) and not torch.allclose(a[1], b[1])
    policy.save_pretrained(tmp_path)
    again = TinyVLAPolicy.from_pretrained(tmp_path).eval()
    assert again.config.language_tokens == 24
    torch.testing.assert_close(again.predict_action_chunk(batch), out)


def test_language_film_starts_unconditioned_and_learns_to_condition_the_keypoints():
    with pytest.raises(ValueError, match="keypoints"):
        small_config(language_film=True)
    torch.manual_seed(0)
    plain = TinyVLAPolicy(small_config(keypoints=4)).eval()
    torch.manual_seed(0)
    film = TinyVLAPolicy(small_config(keypoints=4, language_film=True)).eval()
    film.model.load_state_dict(plain.model.state_dict(), strict=False)
    batch = random_batch(film.config)
    # zero-initialised: the same policy as without FiLM until it trains
    torch.testing.assert_close(film.predict_action_chunk(batch), plain.predict_action_chunk(batch))
    film.train()
    loss, _ = film.forward(batch)
    loss.backward()
    assert film.model.keypoint_film.weight.grad.abs().sum() > 0
    # once it has weights, the keypoints (and so the actions) depend on the words
    with torch.no_grad():
        film.model.keypoint_film.weight.normal_()
    film.eval()
    a = film.predict_action_chunk(dict(batch, task=[BLUE, BLUE]))
    b = film.predict_action_chunk(dict(batch, task=[BLUE, RED]))
    assert torch.equal(a[0], b[0]) and not torch.allclose(a[1], b[1])
