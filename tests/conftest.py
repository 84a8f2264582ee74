"Fixtures shared by several test files."
import pytest


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    "A saved pipeline of untrained tiny parts, with the real MiniLM text encoder (so it loads by name)."
    from dms.pipeline import tiny_random_pipeline
    from dms.text import default_text_encoder
    d = tmp_path_factory.mktemp("tiny_pipeline")
    tiny_random_pipeline(text_encoder=default_text_encoder()).save_pretrained(d)
    return d


@pytest.fixture
def tool():
    "`tool(name)`: the script tools/NAME.py imported as a module (the tools are not part of the package)."
    import importlib.util
    from pathlib import Path
    def load(name: str):
        path = Path(__file__).resolve().parents[1] / "tools" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)
        return mod
    return load
