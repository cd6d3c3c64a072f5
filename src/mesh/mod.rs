//! Objects: mesh loading (OBJ, STL, PLY), checks and safe repairs, the object model
//! (signed distance, closest point, normals), surface sampling, mass properties and
//! convex decomposition.
