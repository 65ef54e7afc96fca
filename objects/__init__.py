"""Object-set definitions (data only): ``primitives.toml``, ``default.toml``, ``pybullet.toml``.

Read by :mod:`cotograsp_gym.objects`; see ``README.md`` in this folder.
"""
