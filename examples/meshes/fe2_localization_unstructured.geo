// The localization study's 1 x 2 specimen as an unstructured mesh of 8-node quadrilaterals (Q8),
// for femxdem's Gmsh reader: 510 elements, 2040 Gauss points at 2 x 2 points each (the 16 x 32 mesh
// has 2048), so that the band's angle can be told apart from a structured mesh's diagonals. The middle of the bottom edge is a
// node (the point support). Regenerate with:
//   gmsh -2 -format msh41 fe2_localization_unstructured.geo -o fe2_localization_unstructured.msh
h = 0.072;  // element size

Point(1) = {0, 0, 0, h};
Point(2) = {0.5, 0, 0, h};
Point(3) = {1, 0, 0, h};
Point(4) = {1, 2, 0, h};
Point(5) = {0, 2, 0, h};

Line(1) = {1, 2};
Line(2) = {2, 3};
Line(3) = {3, 4};
Line(4) = {4, 5};
Line(5) = {5, 1};

Curve Loop(1) = {1, 2, 3, 4, 5};
Plane Surface(1) = {1};

Physical Curve("bottom") = {1, 2};
Physical Curve("right") = {3};
Physical Curve("top") = {4};
Physical Curve("left") = {5};
Physical Surface("specimen") = {1};

Mesh.Algorithm = 6;             // frontal-Delaunay, then recombined into quadrilaterals
Mesh.RecombinationAlgorithm = 2;  // blossom: all quadrilaterals
Mesh.RecombineAll = 1;
Mesh.Smoothing = 10;
Mesh.RandomSeed = 1;
Mesh.ElementOrder = 2;
Mesh.SecondOrderIncomplete = 1;  // 8-node serendipity quadrilaterals
Mesh.MshFileVersion = 4.1;
Mesh.Binary = 0;
