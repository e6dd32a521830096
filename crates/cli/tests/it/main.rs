mod centroid;
