"""The top floor: orchestration. The CLI, the one pipeline, the benchmark suite, the report, scenes.

Everything below it -- the data model (``twin/``), ``recon/``, ``export/``, ``sim_tests/`` and the
capture generator ``twin/synth/`` -- knows nothing of this layer (``tests/test_layers.py``).
"""
