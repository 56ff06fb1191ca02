//! Transfer functions: widgets painted in a level's embedding coordinates, evaluated per landmark or as a raster.
