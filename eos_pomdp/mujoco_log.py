"""MuJoCo's warnings go to Python logging (logger ``eos_pomdp.mujoco``, level WARNING) instead of MuJoCo's default,
which appends them to ``MUJOCO_LOG.TXT`` in the working directory. Imported by the modules that build MuJoCo models;
a handler the program installed itself (``mujoco.set_mju_user_warning``) is kept. MuJoCo's errors are raised as
``mujoco.FatalError`` by its Python bindings and write no file."""

import logging

import mujoco

log = logging.getLogger("eos_pomdp.mujoco")


def _warning(message: str) -> None:
    log.warning("MuJoCo: %s", message)


if mujoco.get_mju_user_warning() is None:
    mujoco.set_mju_user_warning(_warning)
