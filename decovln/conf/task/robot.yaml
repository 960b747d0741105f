# The houses simulator as a streaming robot against robot.server (options: the `robot` group).
name: robot
