"""An unexpected exception inside a tool is ``internal_error`` whose message names the failing
component and the dependency (distribution and version) it arose in, with a hint what to do."""

from __future__ import annotations

import json
from importlib import metadata

import numpy as np
import pytest
from mcp import Client
from mcp.server import MCPServer

from tapas_mcp.config import load_settings
from tapas_mcp.errors import MAX_INTERNAL_MESSAGE, failure_origin, internal_error
from tapas_mcp.ops.runtime import Runtime
from tapas_mcp.server import tools_memory
from tapas_mcp.server._adapter import run_tool

pytestmark = pytest.mark.anyio


@pytest.fixture()
def anyio_backend():
    return "asyncio"


def _error(result) -> dict:
    assert result.is_error and result.structured_content is None
    return json.loads(result.content[0].text)["error"]


async def test_store_memory_names_memory_onnxruntime_and_its_version(tmp_path, monkeypatch):
    import onnxruntime

    original = onnxruntime.InferenceSession.run

    def feeds_it_rejects(self, output_names, feeds, *args, **kwargs):  # onnxruntime's own code raises
        return original(self, output_names, {k: v.astype(np.float32) for k, v in feeds.items()}, *args, **kwargs)

    monkeypatch.setattr(onnxruntime.InferenceSession, "run", feeds_it_rejects)
    rt = Runtime(settings=load_settings(env={}, home=str(tmp_path / "home")), store=None, pool=None)
    server = MCPServer(name="internal-error-test")
    tools_memory.register(server, lambda: rt)
    async with Client(server) as client:
        err = _error(await client.call_tool("store_memory", {"summary": "close the fridge afterwards"}))
    version = metadata.version("onnxruntime")
    assert err["code"] == "internal_error"
    assert err["message"].startswith(f"internal error in store_memory: memory: onnxruntime {version}: ")
    assert "input" in err["message"].split(f"onnxruntime {version}: ", 1)[1].lower()  # the exception's own text
    assert len(err["message"]) <= MAX_INTERNAL_MESSAGE
    assert err["details"]["component"] == "memory" and err["details"]["package"] == "onnxruntime"
    assert err["details"]["version"] == version
    assert "requirements.lock" in err["hint"] and "pip show onnxruntime" in err["hint"]


def test_a_long_exception_text_is_cut():
    err = internal_error("t", ValueError("a very long exception text\n" + 5000 * "x"))
    assert len(err.message) == MAX_INTERNAL_MESSAGE and err.message.endswith("x\u2026")
    assert err.message.startswith("internal error in t: ValueError: a very long exception text xxx")


async def test_run_tool_names_the_package_whose_frame_raised():
    import pydantic

    async def work():
        return pydantic.TypeAdapter(int).validate_python("not a number")

    class Rt:  # run_tool with heavy=False and no workspace needs nothing of the runtime
        warming = False

    res = await run_tool(Rt(), "some_tool", None, {}, work, heavy=False)
    err = _error(res)
    assert err["code"] == "internal_error" and err["details"]["package"] == "pydantic"
    assert err["message"].startswith(f"internal error in some_tool: server: pydantic {metadata.version('pydantic')}: "
                                     "ValidationError: ")


def test_attribute_error_of_a_c_extension_object_names_its_package():
    """tokenizers 1.x removed Tokenizer.no_padding: the AttributeError has no frame in the package,
    the object that lacked the attribute says where it came from."""
    try:
        np.zeros(1).no_padding()
    except AttributeError as exc:
        origin = failure_origin(exc)
        err = internal_error("recall_memory", exc)
    assert (origin.component, origin.package, origin.version) == (None, "numpy", np.__version__)
    assert err.message.startswith(f"internal error in recall_memory: numpy {np.__version__}: AttributeError: ")


def test_a_bug_in_tapas_itself_names_the_component_and_no_package():
    from tapas_mcp.memory import embeddings

    try:
        embeddings.batch_encoder(object())  # an object with neither tokenizers API
    except AttributeError as exc:
        err = internal_error("store_memory", exc)
    assert err.message == ("internal error in store_memory: memory: AttributeError: "
                           "'object' object has no attribute 'no_padding'")
    assert err.details == {"exception": "AttributeError", "component": "memory"}
    assert "report it" in err.hint
