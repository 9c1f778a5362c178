# @package _global_
# The default: the group defaults, sized for a 2-core CPU.
profile_name: demo
