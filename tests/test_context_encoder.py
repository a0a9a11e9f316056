"""ContextEncoder: contexts as network inputs, one-hot or as they are, or blind."""

from __future__ import annotations

import pytest
import torch
from torchrl.data import Categorical, Unbounded

from torchrl_sds import ContextEncoder


class TestContextEncoder:
    def test_one_hot(self):
        encoder = ContextEncoder(Categorical(4, dtype=torch.int64))
        features = encoder(torch.tensor([[3, 1]]))
        assert features.shape == (1, 2, 4) and encoder.out_features == 4
        torch.testing.assert_close(features[0, 0], torch.tensor([0.0, 0.0, 0.0, 1.0]))

    def test_float_contexts_pass_through(self):
        encoder = ContextEncoder(Unbounded(shape=(2,)))
        context = torch.randn(3, 5, 2)
        torch.testing.assert_close(encoder(context), context)

    @pytest.mark.parametrize("spec", [Categorical(3, dtype=torch.int64), Unbounded(shape=(2,))], ids=["cat", "float"])
    def test_blind_has_the_same_shape_and_no_information(self, spec):
        context = spec.rand((6,))
        seeing, blind = ContextEncoder(spec)(context), ContextEncoder(spec, blind=True)(context)
        assert blind.shape == seeing.shape and not blind.any()
