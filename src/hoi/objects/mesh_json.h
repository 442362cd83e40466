// Reads the scanned meshes that `make setup` converts from npm packages (bunny, teapot) into
// {"positions": [[x, y, z], ...], "cells": [[i, j, k], ...]} JSON files.
#pragma once
#include <string>

#include "hoi/geometry/mesh.h"

namespace hoi::objects {

// The mesh in the file's own units and axes; throws hoi::Error naming the file and the bad field.
geometry::TriMesh load_json_mesh(const std::string& path);

}  // namespace hoi::objects
