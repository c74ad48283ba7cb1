"""The pi05 adapter against LeRobot's own forward, on the tiny random-init model of pi05's exact architecture."""

import numpy as np
import pytest
import torch

pytest.importorskip("lerobot")

from premover_data.backbones.pi05 import Pi05Prefix, load_policy  # noqa: E402
from premover_data.backbones.tokenizer import SplintrGemma, load_tokenizer  # noqa: E402


@pytest.fixture(scope="module")
def encoder(backbone_dir):
    return Pi05Prefix(load_policy(backbone_dir), load_tokenizer(backbone_dir), layer=12)


@pytest.fixture(scope="module")
def views():
    rng = np.random.default_rng(0)
    return {v: rng.integers(0, 256, (2, 224, 224, 3), dtype=np.uint8) for v in ("agentview", "eye_in_hand")}


def test_captured_layer_equals_lerobots_own_forward(encoder, views):
    from lerobot.policies.common.vla_utils import make_att_2d_masks, prepare_attention_masks_4d

    embs, masks = encoder.embed_images(views)
    tokens = encoder.tokenize(["pick up the black bowl", "pick up"], [None, None])
    ours = encoder.hidden(embs, masks, tokens)
    images = [encoder.preprocess(v) for v in views.values()]
    with torch.inference_mode():
        full, pad, att = encoder.model.embed_prefix(images, [torch.ones(2, dtype=torch.bool)] * 2, tokens.ids,
                                                   tokens.mask)
        out = encoder.lm.forward(inputs_embeds=full, attention_mask=prepare_attention_masks_4d(
            make_att_2d_masks(pad, att)), position_ids=torch.cumsum(pad, 1) - 1, output_hidden_states=True,
            use_cache=False)
    assert len(out.hidden_states) == 19  # embeddings + 18 layers: the tiny model keeps pi05's depth
    torch.testing.assert_close(ours, out.hidden_states[13], rtol=0, atol=0)
    assert not torch.equal(ours, out.hidden_states[12])


def test_image_hidden_states_depend_on_the_prefix_text(encoder, views):
    embs, masks = encoder.embed_images({k: v[:1] for k, v in views.items()})
    a = encoder.hidden(embs, masks, encoder.tokenize(["pick up the black bowl"], [None]))
    b = encoder.hidden(embs, masks, encoder.tokenize(["pick up the plate"], [None]))
    assert (a[0, :512] - b[0, :512]).abs().max() > 1e-4


def test_right_padding_does_not_change_real_tokens(encoder, views):
    embs, masks = encoder.embed_images({k: v[:1] for k, v in views.items()})
    alone = encoder.hidden(embs, masks, encoder.tokenize(["pick"], [None]))
    both = encoder.tokenize(["pick", "pick up the black bowl between the plate and the ramekin"], [None, None])
    batched = encoder.hidden(embs.expand(2, -1, -1), masks.expand(2, -1), both)
    n = alone.shape[1]
    torch.testing.assert_close(batched[0, :n], alone[0], rtol=1e-5, atol=1e-5)


def test_token_spans_map_back_to_the_prefix_words(encoder):
    tok = SplintrGemma()
    prefix = "put the yellow and white mug"
    tokens = encoder.tokenize([prefix], [None])
    a, e = tokens.spans[0]
    assert tok._tok.decode(tokens.ids[0, a:e].tolist()).strip() == prefix
    assert tokens.ids[0, 0].item() == tok.bos_id and a == 1
    assert tokens.ids[0, -1].item() == tok.encode("\n", add_bos=False).ids[0]  # openpi's separate "\n"


def test_splintr_gives_gemma_ids():
    enc = SplintrGemma().encode("pick up the black bowl")
    assert enc.ids == [2, 18075, 908, 573, 2656, 14581]
    assert enc.spans == [(0, 0), (0, 4), (4, 7), (7, 11), (11, 17), (17, 22)]


def test_offline_vocabulary_gives_paligemmas_ids_for_real_instructions():
    """Every LIBERO (4 suites) and packaged VLA-Arena instruction, and both prompt formats' pieces, against ids from a
    published Gemma tokenizer this project does not use (tests/data/paligemma_token_ids.json says which; made by
    scripts/reference/paligemma_token_ids.py)."""
    import json
    from pathlib import Path

    pinned = json.loads((Path(__file__).parent / "data" / "paligemma_token_ids.json").read_text())["ids"]
    assert len(pinned) >= 150 and sum(map(len, pinned.values())) > 2000
    ours = load_tokenizer(None)
    wrong = {t: ours.encode(t, add_bos=False).ids for t, ids in pinned.items() if ours.encode(t, add_bos=False).ids != ids}
    assert not wrong
