"""eos_pomdp.bench — every benchmark and experiment, apart from the product (which never imports it).

- :mod:`~eos_pomdp.bench.segment`: single-image segmentation quality (the paper's Table I), on a dataset folder;
- :mod:`~eos_pomdp.bench.sim_dataset`: writes a simulated dataset with ground truth for it;
- :mod:`~eos_pomdp.bench.embodied`: F and F_n before and after each push (the paper's Table II), and replays;
- :mod:`~eos_pomdp.bench.oracle`: one push choice judged by executing every candidate, and the oracle's closed loop;
- :mod:`~eos_pomdp.bench.belief`, :mod:`~eos_pomdp.bench.planner`, :mod:`~eos_pomdp.bench.tracking`: timings and
  accuracy of the belief operations, of one plan and of mask tracking;
- :mod:`~eos_pomdp.bench.segment_image`: the ``segment`` command, one image from disk to an overlay PNG and JSON;
- :mod:`~eos_pomdp.bench.demo`: the main job, a simulated ambiguous scene with pictures;
- :mod:`~eos_pomdp.bench.results`: the per-scene rows every scene-level benchmark writes as it goes (``.jsonl``,
  ``--resume``, failures recorded), :mod:`~eos_pomdp.bench.distributed`: those scenes run on Ray workers
  (``--workers``, ``--address``), :mod:`~eos_pomdp.bench.merge`: partial runs merged into one summary, and
  :mod:`~eos_pomdp.bench.compare`: two result files compared, timings ignored.
"""
