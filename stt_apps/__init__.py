"""The application layer of stt-env: what runs on top of the envs and the policies.

* ``evaluation``: the episode runner (``run_episode``) and the tube certificate
  (Theorems 1-2 checked on a recorded episode);
* ``metrics``: one definition of each reported quantity (success,
  collision-free, arrival, clearance, act time with the first call apart);
* ``compare``: the comparison study (``stt-env compare``);
* ``plotting``: paper-style figures and videos of a recorded episode;
* ``cli``: the ``stt-env`` command.

Layers (docs/architecture.md): ``stt_env`` (worlds, scenarios, sensing,
monitor, rewards, rendering) <- ``policies`` <- ``stt_apps`` and ``train``.
Nothing below imports from here.
"""
