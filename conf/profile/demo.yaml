# @package _global_
# The default: a meaningful result on a 2-core CPU in well under an hour (the group defaults).
profile_name: demo
