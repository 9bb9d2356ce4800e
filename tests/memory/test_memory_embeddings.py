"""The offline embedding function: NOTES.md §3 figures, shape, normalisation, no default EF."""

from __future__ import annotations

import numpy as np
import pytest

from tapas_mcp.memory.chroma import ChromaServices
from tapas_mcp.memory.embeddings import EMBEDDING_DIM, MiniLMEmbeddingFunction, cosine

FRIDGE = "for problems involving the fridge, close the fridge afterwards"
FRIDGE_PARAPHRASE = "When the task uses the refrigerator, shut its door at the end"
UNRELATED = "The blocks world has four stacked cubes on a table"
EF = MiniLMEmbeddingFunction()  # this file's instance (the model loads on first use)


def test_cosine_figures_from_notes():
    assert cosine(FRIDGE, FRIDGE_PARAPHRASE, EF) == pytest.approx(0.71, abs=0.03)
    assert abs(cosine(FRIDGE, UNRELATED, EF)) < 0.15


def test_vectors_are_unit_and_batch_independent():
    ef = EF
    texts = ["a", "a much longer sentence about stacking blocks on a table " * 5, FRIDGE]
    out = ef(texts)
    assert len(out) == 3 and all(len(v) == EMBEDDING_DIM for v in out)
    assert np.allclose(np.linalg.norm(np.array(out), axis=1), 1.0, atol=1e-5)
    single = ef([FRIDGE])[0]
    assert float(np.dot(single, out[2])) > 0.999  # padding in a batch does not change a vector


def test_long_text_is_truncated_not_an_error():
    v = EF.encode(["word " * 5000])
    assert v.shape == (1, EMBEDDING_DIM)


def test_chromadb_protocol_and_config_roundtrip():
    ef = EF
    assert MiniLMEmbeddingFunction.name() == "tapas-minilm-l6-v2-int8"
    assert ef.default_space() == "cosine"
    again = MiniLMEmbeddingFunction.build_from_config(ef.get_config())
    assert isinstance(again, MiniLMEmbeddingFunction) and again.model_path == ef.model_path


def test_one_embedding_function_per_owner_and_files():
    a, b = ChromaServices(), ChromaServices()
    ef = a.embedding_function()
    assert a.embedding_function() is ef  # the runtime's memory and index share one model load
    assert b.embedding_function() is not ef  # two owners share nothing


def test_missing_model_file_is_a_config_error(tmp_path):
    from tapas_mcp.errors import ConfigError

    ef = MiniLMEmbeddingFunction(model_path=str(tmp_path / "nope.onnx"))
    with pytest.raises(ConfigError) as ei:
        ef(["x"])
    assert ei.value.code == "embedding_model_missing"


def test_installed_tokenizers_pads_to_the_longest_and_truncates_at_max_tokens():
    """The settings reach the installed tokenizers (1.x or 0.x): the file's own fixed 128 is replaced."""
    from tokenizers import Tokenizer

    from tapas_mcp.memory.embeddings import MAX_TOKENS, batch_encoder, default_tokenizer_path

    enc = batch_encoder(Tokenizer.from_file(str(default_tokenizer_path())))
    short = enc.encode_batch(["a", "close the fridge"])
    assert [len(e.ids) for e in short] == [len(short[1].ids)] * 2 and len(short[1].ids) < 128
    assert short[0].attention_mask == [1, 1, 1] + [0] * (len(short[1].ids) - 3)  # [CLS] a [SEP] + [PAD]s
    assert short[0].ids[3:] == [0] * (len(short[1].ids) - 3)
    long = enc.encode_batch(["a", "word " * 5000])
    assert [len(e.ids) for e in long] == [MAX_TOKENS, MAX_TOKENS]
    assert sum(long[1].attention_mask) == MAX_TOKENS and sum(long[0].attention_mask) == 3


class _Tokenizer1x:
    """The surface of tokenizers 1.x that batch_encoder uses: settings as properties, compile()."""

    def __init__(self):
        self.padding = self.truncation = "from the file"
        self.compiled_with = None

    def compile(self):
        self.compiled_with = (self.padding, self.truncation)
        return ("compiled", self.compiled_with)


class _Tokenizer0x:
    """The surface of tokenizers 0.x that batch_encoder uses: configuring methods."""

    def __init__(self):
        self.calls = []

    def no_padding(self):
        self.calls.append(("no_padding",))

    def enable_truncation(self, max_length):
        self.calls.append(("enable_truncation", max_length))

    def enable_padding(self, **kw):
        self.calls.append(("enable_padding", kw))


def test_batch_encoder_on_the_1x_api_compiles_with_padding_and_truncation(monkeypatch):
    import sys
    import types

    from tapas_mcp.memory.embeddings import MAX_TOKENS, batch_encoder

    fake = types.ModuleType("tokenizers")
    fake.Padding = lambda **kw: ("Padding", kw)
    fake.Truncation = lambda **kw: ("Truncation", kw)
    monkeypatch.setitem(sys.modules, "tokenizers", fake)
    tok = _Tokenizer1x()
    assert batch_encoder(tok) == ("compiled", tok.compiled_with)
    assert tok.compiled_with == (("Padding", {"pad_id": 0, "pad_token": "[PAD]"}),
                                 ("Truncation", {"max_length": MAX_TOKENS}))


def test_batch_encoder_on_the_0x_api_configures_the_tokenizer_itself():
    from tapas_mcp.memory.embeddings import MAX_TOKENS, batch_encoder

    tok = _Tokenizer0x()
    assert batch_encoder(tok) is tok
    assert tok.calls == [("no_padding",), ("enable_truncation", MAX_TOKENS),
                         ("enable_padding", {"pad_id": 0, "pad_token": "[PAD]"})]
