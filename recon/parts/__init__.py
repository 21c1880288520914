"""Part labels for the reconstruction, from whatever the capture holds.

Layers, each a module:

* :mod:`~recon.parts.labels` -- :class:`PartLabels`, the interface to the reconstruction, and the
  capture's own consistent labels;
* :mod:`~recon.parts.source` -- which way the labels are made (:func:`part_labels_for`);
* :mod:`~recon.parts.consistency` -- per-view masks made consistent across views and states;
* :mod:`~recon.parts.motion` -- no masks: parts found from the motion between the two states, in
  stages (:mod:`~recon.parts.evidence`, :mod:`~recon.parts.candidates`, :mod:`~recon.parts.turns`,
  :mod:`~recon.parts.growing`, :mod:`~recon.parts.selection`, :mod:`~recon.parts.splitting`);
* :mod:`~recon.parts.config` -- every threshold of them, :class:`PartsConfig`.
"""

from recon.parts.config import MaskConfig, MotionConfig, PartsConfig
from recon.parts.labels import PartLabels, labels_from_capture, score_labels
from recon.parts.source import LABEL_MODES, part_labels_for

__all__ = ["LABEL_MODES", "MaskConfig", "MotionConfig", "PartLabels", "PartsConfig", "labels_from_capture",
           "part_labels_for", "score_labels"]
