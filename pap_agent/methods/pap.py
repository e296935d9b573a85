"""PAP itself as a `Method`: `pap_agent.pipeline.predict` with the config's options."""

from __future__ import annotations

import dataclasses

from ..pipeline import Prediction, predict


@dataclasses.dataclass(frozen=True)
class PapMethod:
    """The PAP pipeline (routing, adaptive gaze, cascaded grounding, back-projection); every option is the config's."""

    name: str = "pap"
    needs: tuple[str, ...] = ("vlm", "detector", "segmenter")
    segmenter_dtype: str = "auto"  # SAM-2 under bf16 autocast on CUDA (hf_sam.SEGMENTER_DTYPES)

    def identity(self) -> dict:
        """Just the name: the pipeline's options are the run's ``config``."""
        return dict(name=self.name)

    def predict(self, image, task: str, config=None, *, vlm, detector, segmenter) -> Prediction:
        """`pap_agent.pipeline.predict`."""
        return predict(image, task, config, vlm=vlm, detector=detector, segmenter=segmenter)


METHOD = PapMethod()
