"""The context-agnostic baseline: SDS with networks that never see the context."""

from __future__ import annotations

import dataclasses

from torchrl_sds.baselines.labelling import Labelling, LabellingSettings, context_conditioning, label_with_sds
from torchrl_sds.suite import LoadedTask

__all__ = ["label_context_agnostic"]


def label_context_agnostic(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """SDS's buffer, with zero context features (:class:`~torchrl_sds.ContextEncoder` with ``blind=True``)."""
    sds = label_with_sds(loaded, settings)
    return dataclasses.replace(
        sds, conditioning=context_conditioning(loaded.context_spec, blind=True), description=f"{sds.description}, blind"
    )
