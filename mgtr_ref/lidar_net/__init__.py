"""The LiDAR feature extractor (paper Sec. III-A.2, IV-B): our small pretrained, frozen voxel
segmentation network in place of LidarMultiNet.

``voxelize`` (sweep -> voxels and their point statistics), ``network`` (``LidarSegNet``),
``extractor`` (shipped weights -> the 57-d voxel features V), ``pretrain``
(``mgtr-ref lidar-pretrain``) and ``av2`` (reading an Argoverse 2 sweep).

Taught in notebook 05b (``notebooks/05b_lidar_extractor.ipynb``).
"""
