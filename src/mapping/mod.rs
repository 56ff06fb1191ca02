//! Level maps: which landmark stands for each voxel at the selected level, and the nearest-neighbour backends of the full-data renderer.
