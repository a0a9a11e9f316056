import importlib.util
import sys
from pathlib import Path

import pytest
import torch

DEVICES = [torch.device("cpu")] + ([torch.device("cuda:0")] if torch.cuda.is_available() else [])


@pytest.fixture(params=DEVICES, ids=str)
def device(request):
    return request.param


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def load_script(relative_path: str):
    """A script of the repository (``examples/...``, ``benchmarks/...``) loaded as a module, and
    registered in ``sys.modules`` under its file name, where dataclasses look their module up.
    Its folder goes on ``sys.path``, as when Python runs it (benchmarks import ``seed_stats``)."""
    path = Path(__file__).parents[1] / relative_path
    if str(path.parent) not in sys.path:
        sys.path.insert(0, str(path.parent))
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
