"""eos_pomdp.perception.net: the RGB-D segmentation network trained in the project's simulator.

- :mod:`.backend` — ``SEGMENTERS["net"]`` / ``DETECTORS["net"]``: the network as a promptable segmenter and a
  top-down detector (importing this package registers them; JAX and the weights load when one is built);
- :mod:`.model` — the network (an Equinox UNet: foreground + centre votes) and its input features;
- :mod:`.cluster` — mean shift of the centre votes, in metres;
- :mod:`.weights` — the safetensors weight file with its version and checksum (shipped in ``weights/``);
- :mod:`.train` — training on simulated views (:mod:`eos_pomdp.sim.randomize`), resumable.
"""

from eos_pomdp.perception.net.backend import NetSegmenter, NetSegmenterConfig, NetTopDown

__all__ = ["NetSegmenter", "NetSegmenterConfig", "NetTopDown"]
