// The tokenizer commands besides `train` (cmd_tokenizer_tools.cpp): encode, decode, eval, bench.
#pragma once
namespace CLI {
class App;
}
namespace hoi::cli {
struct GlobalOptions;
void register_tokenizer_tools(CLI::App& tokenizer, GlobalOptions& global);
}  // namespace hoi::cli
