"""The numeric path as it was before issue #16's compiled step, kept as the reference.

These modules are the implementations of ``controller`` at the commit before the
compiled path (``git show dffc07d:controller/...``): the laws with numpy arithmetic, the
allocator whose force→speed allocated, the pipeline as a sequence of Python calls. They
are not used by the product: the equality tests (``tests/controller/test_compiled_equal.py``,
``tests/service/test_pipeline_equal.py``) run the same inputs through both and require the
same outputs. Only the imports were changed (to each other; the fuzzy partition, which the
compiled path did not rewrite, is the product's own); the arithmetic is verbatim.
``estimator_py.py`` is ``controller/estimation/estimator.py`` as it was before the sample path
was compiled (``git show d4f511a:controller/estimation/estimator.py``, verbatim), the
reference of ``tests/service/test_estimator_equal.py``.
"""
