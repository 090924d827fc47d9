"""exosim: a MuJoCo testbed for hip-exoskeleton control with learned joint-moment estimation.

Importing a module of exosim imports only what that module needs: the Gymnasium env ids are
registered by `import exosim.envs` (`exosim.envs.__init__`).
"""
