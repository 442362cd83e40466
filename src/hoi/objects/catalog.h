// The catalogue of objects hoigpt knows: GRAB-like rigid objects and ARCTIC-like articulated
// ones, each defined by its parts (unions of analytic solids, or a scanned mesh) in metres.
#pragma once
#include <string>
#include <vector>

#include "hoi/objects/object.h"

namespace hoi::objects {

// Every object name, rigid ones first, then articulated ones.
const std::vector<std::string>& catalog_names();
// The definition of `name` (scanned meshes are read from the asset folder); throws hoi::Error
// listing the known names when there is no such object.
ObjectDefinition make_definition(const std::string& name);
// "unknown object 'x'; known objects: a, b, ..." for callers that check names themselves.
std::string unknown_object_message(const std::string& name);

}  // namespace hoi::objects
