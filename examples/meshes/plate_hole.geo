// A square plate with a central circular hole, 6-node triangles (T6), for femxdem's Gmsh
// reader. Regenerate with: gmsh -2 -order 2 -format msh41 plate_hole.geo -o plate_hole.msh
L = 1.0;     // side
R = 0.2;     // hole radius
h = 0.12;    // element size on the outer edges
hh = 0.06;   // element size on the hole

Point(1) = {0, 0, 0, h};
Point(2) = {L, 0, 0, h};
Point(3) = {L, L, 0, h};
Point(4) = {0, L, 0, h};
Point(5) = {L/2, L/2, 0, hh};
Point(6) = {L/2 + R, L/2, 0, hh};
Point(7) = {L/2, L/2 + R, 0, hh};
Point(8) = {L/2 - R, L/2, 0, hh};
Point(9) = {L/2, L/2 - R, 0, hh};

Line(1) = {1, 2};
Line(2) = {2, 3};
Line(3) = {3, 4};
Line(4) = {4, 1};
Circle(5) = {6, 5, 7};
Circle(6) = {7, 5, 8};
Circle(7) = {8, 5, 9};
Circle(8) = {9, 5, 6};

Curve Loop(1) = {1, 2, 3, 4};
Curve Loop(2) = {5, 6, 7, 8};
Plane Surface(1) = {1, 2};

Physical Curve("bottom") = {1};
Physical Curve("right") = {2};
Physical Curve("top") = {3};
Physical Curve("left") = {4};
Physical Curve("hole") = {5, 6, 7, 8};
Physical Surface("plate") = {1};

Mesh.ElementOrder = 2;
Mesh.MshFileVersion = 4.1;
Mesh.Binary = 0;
