"""The sample town (paper Sec. IV-A stand-in; work in progress): SUMO road networks, their WOMD
maps, SUMO traffic, and WOMD scenarios cut from it. LiDAR and the simulate command follow.
"""
