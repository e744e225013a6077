# One of several robots on one domain: start each pair under its own namespace
# (-r __ns:=/robot1); only the first simulator publishes the global /clock.
/robot1/sim_node:
  ros__parameters:
    seed: 1
    publish_clock: true
/robot2/sim_node:
  ros__parameters:
    seed: 2
    publish_clock: false
/**/policy_node:
  ros__parameters:
    controller: flow_compensating
