"""dms: Dynamic Motion Synthesis. Whole-body motion from text and audio (Anisetty & Hays)."""
__version__ = "0.1.0"

# Heavy parts import lazily so `import dms` stays fast and has no side effects.
_LAZY = {"DMS": "dms.pipeline", "Motion": "dms.motion", "get_skeleton": "dms.skeleton"}

def __getattr__(name):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'dms' has no attribute {name!r}")

__all__ = ["__version__", *_LAZY]
