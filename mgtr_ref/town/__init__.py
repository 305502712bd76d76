"""The sample town (issue in progress): SUMO road networks and their WOMD maps.

Traffic, LiDAR and scenario cutting follow in later modules.
"""
