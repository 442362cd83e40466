// `hoigpt serve`: an HTTP server (cpp-httplib) for a web page that browses dataset folders and
// turns sentences into interactions to watch in 3D (docs/serve.md). Routes:
//   GET  /                                    the page (web/index.html, web/app.js, built in)
//   GET  /vendor/<file>                       three.js and its loaders from the asset folder
//   GET  /api/status                          what is served; whether generation is available and why not
//   GET  /api/datasets                        the dataset folders
//   GET  /api/datasets/<name>/sequences       ?offset=&limit=&q=&split= : paged, searched
//   GET  /api/datasets/<name>/sequences/<id>  the manifest line, with per-frame contact and depth
//   GET  /api/datasets/<name>/sequences/<id>.glb   the animated sequence (cached)
//   POST /api/generate  {text, seconds, samples, seed}     text -> HOI on a bounded queue
//   POST /api/caption   {dataset, id}                      HOI -> text
//   POST /api/complete  {dataset, id, task}                predict | interpolate | handgen
//   GET  /api/generated/<id>.glb              a generated sequence (the last 32 are kept)
// Every error is {"error": message} with a 4xx/5xx status; a full queue is 503.
#pragma once
#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <memory>
#include <string>
#include <vector>

namespace hoi::serve {

struct ServeOptions {
  std::string host = "127.0.0.1";        // the address to listen on (127.0.0.1: this machine only)
  int port = 8080;                       // 0: a free port (Server::port says which)
  std::string model;                     // HOIGPT model folder for the tasks ("": none; the page says so)
  std::vector<std::string> data;         // dataset folders to browse
  size_t max_body_bytes = 64 << 10;      // larger request bodies are answered 413
  size_t max_text_chars = 500;           // longest sentence to generate from
  double max_seconds = 30;               // longest generation
  int max_samples = 4;                   // samples per request
  size_t queue = 4;                      // tasks waiting or running at once; beyond, 503
  std::string vendor_dir;                // three.js files ("": ASSETS/three from `make setup`)
  std::ostream* log = nullptr;           // one line per request (nullptr: none)
};

class Server {
 public:
  // Opens the datasets and the model; a model that fails to load leaves the tasks unavailable
  // with the reason (GET /api/status, and each task route answers 503 with it).
  explicit Server(ServeOptions options);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Binds host:port (throws hoi::Error naming them when it cannot) and returns the port.
  int bind();
  void listen();  // serves until stop(); bind() first
  void stop();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hoi::serve
