# A realtime run at twice the wall clock, forever, with a little sensor noise: what a robot
# demo or a live rerun view looks like.
/**/sim_node:
  ros__parameters:
    mode: realtime
    real_time_factor: 2.0
    episodes: 0
    noise.velocity_std: 0.01
    cmd_timeout: 0.5
/**/policy_node:
  ros__parameters:
    ckpt: velhist.pt
/**/viz_node:
  ros__parameters:
    sink: auto
