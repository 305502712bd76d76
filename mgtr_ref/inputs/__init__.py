"""Model inputs (paper Sec. III-A): agent and multi-granular map polylines, LiDAR voxels,
motion-aware context search, and the batches the model reads.
"""
