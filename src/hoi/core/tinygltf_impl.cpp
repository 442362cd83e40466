// The one translation unit that compiles tinygltf (header-only); images are never decoded or
// written, so the stb image libraries stay out (DESIGN §2).
#define TINYGLTF_IMPLEMENTATION
#include <tiny_gltf.h>
