"""exosim: a MuJoCo testbed for hip-exoskeleton control with learned joint-moment estimation."""

import gymnasium

gymnasium.register(id="exosim/HipExo-v0", entry_point="exosim.envs.hip_exo:HipExoEnv")
gymnasium.register(id="exosim/HipExoRandom-v0", entry_point="exosim.envs.hip_exo:HipExoEnv",
                   kwargs={"randomize": True})
gymnasium.register(id="exosim/HipExoStartStop-v0", entry_point="exosim.envs.hip_exo:HipExoEnv",
                   kwargs={"protocol": "start-stop"})
