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
