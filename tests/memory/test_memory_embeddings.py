"""The offline embedding function: NOTES.md §3 figures, shape, normalisation, no default EF."""

from __future__ import annotations

import numpy as np
import pytest

from tapas_mcp.memory.embeddings import EMBEDDING_DIM, MiniLMEmbeddingFunction, cosine, get_embedding_function

FRIDGE = "for problems involving the fridge, close the fridge afterwards"
FRIDGE_PARAPHRASE = "When the task uses the refrigerator, shut its door at the end"
UNRELATED = "The blocks world has four stacked cubes on a table"


def test_cosine_figures_from_notes():
    assert cosine(FRIDGE, FRIDGE_PARAPHRASE) == pytest.approx(0.71, abs=0.03)
    assert abs(cosine(FRIDGE, UNRELATED)) < 0.15


def test_vectors_are_unit_and_batch_independent():
    ef = get_embedding_function()
    texts = ["a", "a much longer sentence about stacking blocks on a table " * 5, FRIDGE]
    out = ef(texts)
    assert len(out) == 3 and all(len(v) == EMBEDDING_DIM for v in out)
    assert np.allclose(np.linalg.norm(np.array(out), axis=1), 1.0, atol=1e-5)
    single = ef([FRIDGE])[0]
    assert float(np.dot(single, out[2])) > 0.999  # padding in a batch does not change a vector


def test_long_text_is_truncated_not_an_error():
    v = get_embedding_function().encode(["word " * 5000])
    assert v.shape == (1, EMBEDDING_DIM)


def test_chromadb_protocol_and_config_roundtrip():
    ef = get_embedding_function()
    assert MiniLMEmbeddingFunction.name() == "tapas-minilm-l6-v2-int8"
    assert ef.default_space() == "cosine"
    again = MiniLMEmbeddingFunction.build_from_config(ef.get_config())
    assert again is ef  # the shared, already-loaded instance


def test_missing_model_file_is_a_config_error(tmp_path):
    from tapas_mcp.errors import ConfigError

    ef = MiniLMEmbeddingFunction(model_path=str(tmp_path / "nope.onnx"))
    with pytest.raises(ConfigError) as ei:
        ef(["x"])
    assert ei.value.code == "embedding_model_missing"
