"""The applications on top of the library: the ``plir`` command (:mod:`.cli`), the demo, the Chapter 6
reproductions and the benchmarks.
"""
