"""The studies the notebooks run, one module per notebook (or system), one function a study.

Each study is a list of independent runs (one per seed and setting), so the same seeds
give the same numbers however they are scheduled (:mod:`iiir.parallel`).
"""
