# Lockstep evaluation: the simulator waits for every command, so the run reproduces the
# in-process rollout of the same seed. Use with
#   sim_node --ros-args --params-file lockstep_eval.yaml
#   policy_node --ros-args --params-file lockstep_eval.yaml
/**/sim_node:
  ros__parameters:
    mode: lockstep
    episodes: 10
    seed: 0
    preset: paper
    wait_subscribers: 1
    lockstep_timeout: 30.0
/**/policy_node:
  ros__parameters:
    ckpt: velhist.pt
