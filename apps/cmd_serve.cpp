// `hoigpt serve`: the web page to browse datasets and watch generated interactions (docs/serve.md).
#include <CLI/CLI.hpp>

#include <csignal>
#include <iostream>
#include <memory>

#include "apps/cli.h"
#include "hoi/serve/server.h"

namespace hoi::cli {
namespace {

serve::Server* running = nullptr;
void on_signal(int) {
  if (running) running->stop();
}

int run_serve(serve::ServeOptions o, bool quiet) {
  if (!quiet) o.log = &std::cerr;
  serve::Server server(o);
  const int port = server.bind();
  std::cout << "serve: http://" << o.host << ":" << port << "/ (" << o.data.size() << " dataset folder(s)"
            << (o.model.empty() ? ", no model" : ", model " + o.model) << "); Ctrl-C stops" << std::endl;
  running = &server;
  std::signal(SIGINT, on_signal);
  std::signal(SIGTERM, on_signal);
  server.listen();
  running = nullptr;
  std::cout << "serve: stopped\n";
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto o = std::make_shared<serve::ServeOptions>();
  auto quiet = std::make_shared<bool>(false);
  auto* s = app.add_subcommand("serve", "a web page to browse datasets and generate interactions, watched in 3D");
  s->add_option("--model", o->model, "HOIGPT model folder for generation, captions and completion");
  s->add_option("--data", o->data, "dataset folders to browse (several allowed)");
  s->add_option("--host", o->host, "address to listen on (127.0.0.1: this machine only)")->capture_default_str();
  s->add_option("--port", o->port, "port (0: any free one)")->capture_default_str();
  s->add_option("--queue", o->queue, "tasks waiting or running at once; more are answered 503")->capture_default_str();
  s->add_option("--max-seconds", o->max_seconds, "longest generation a request may ask for")->capture_default_str();
  s->add_flag("--quiet", *quiet, "no line per request on stderr");
  s->callback([o, quiet, &g] { g.action = [o, quiet] { return run_serve(*o, *quiet); }; });
});

}  // namespace
}  // namespace hoi::cli
