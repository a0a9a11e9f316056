"""SDS with networks that never see the context: what SDS's own data give without the context."""

from __future__ import annotations

import dataclasses

from sds_paper.baselines.labelling import Labelling, LabellingSettings, context_conditioning, label_with_sds
from torchrl_sds.suite import LoadedTask

__all__ = ["label_with_blind_sds"]


def label_with_blind_sds(loaded: LoadedTask, settings: LabellingSettings) -> Labelling:
    """SDS's buffer, with zero context features (:class:`~torchrl_sds.ContextEncoder` with ``blind=True``).

    The networks learn to reach the union of the training contexts' goal sets; this is not
    the paper's context-agnostic baseline (:func:`~sds_paper.baselines.context_agnostic.label_context_agnostic`).
    """
    sds = label_with_sds(loaded, settings)
    return dataclasses.replace(
        sds, conditioning=context_conditioning(loaded.context_spec, blind=True), description=f"{sds.description}, blind"
    )
