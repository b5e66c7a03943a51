"""Evaluation of a saved object map against annotated ground truth (thesis chapter 7; ROS-free).

- :mod:`semantic_mapping.eval.labelcloud`: labelCloud's JSON annotations (read and write) and the
  points of a cloud inside an oriented box.
- :mod:`semantic_mapping.eval.metrics`: Dice matching (Algorithm 4, or one-to-one), TP/FP/FN,
  AP (Algorithm 5), mAP (Algorithm 6), macro precision/recall/F1 and mLP over Dice thresholds.
- :mod:`semantic_mapping.eval.evaluate`: ground truth from a reference cloud, the whole
  evaluation of a map directory (:class:`~semantic_mapping.eval.evaluate.EvalResult`).
- :mod:`semantic_mapping.eval.plots`: the PNG plots of an evaluation, and the top-down picture
  of any saved map.
- :mod:`semantic_mapping.eval.report`: report.json, report.md, the terminal table, and the
  plots written beside them.

Imports go one way: ``report`` -> ``plots`` -> ``evaluate`` -> ``metrics``, ``labelcloud``.
"""
