#include "hoi/serve/server.h"

#include "hoi/core/error.h"

#if HOIGPT_HAVE_HTTPLIB
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <map>
#include <mutex>
#include <ostream>

#include "hoi/core/assets.h"
#include "hoi/core/files.h"
#include "hoi/core/whole_number.h"
#include "hoi/objects/library.h"
#include "hoi/serve/catalog.h"
#include "hoi/serve/job_queue.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/templates.h"

namespace hoi::serve {

// The page, compiled in from web/ by CMakeLists.txt.
const char* page_html();
const char* page_js();

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr size_t kGeneratedKept = 32;

// A status the handlers throw: the answer's code and message.
struct HttpError : std::runtime_error {
  int status;
  HttpError(int s, const std::string& m) : std::runtime_error(m), status(s) {}
};

void send_json(httplib::Response& res, const json& j, int status = 200) {
  res.status = status;
  res.set_content(j.dump(), "application/json");
}

json parse_body(const httplib::Request& req) {
  auto j = json::parse(req.body, nullptr, false);
  if (j.is_discarded() || !j.is_object()) throw HttpError(400, "the request body must be a JSON object");
  return j;
}

std::string string_field(const json& j, const std::string& key, bool required = true) {
  if (!j.contains(key)) {
    if (required) throw HttpError(400, "the request needs \"" + key + "\"");
    return "";
  }
  if (!j[key].is_string()) throw HttpError(400, "\"" + key + "\" must be a string");
  return j[key].get<std::string>();
}

double number_field(const json& j, const std::string& key, double fallback, double lo, double hi) {
  if (!j.contains(key)) return fallback;
  if (!j[key].is_number()) throw HttpError(400, "\"" + key + "\" must be a number");
  const double v = j[key].get<double>();
  if (!(v >= lo && v <= hi))
    throw HttpError(400, "\"" + key + "\" must be from " + std::to_string(lo) + " to " + std::to_string(hi));
  return v;
}

int64_t query_int(const httplib::Request& req, const std::string& key, int64_t fallback) {
  if (!req.has_param(key.c_str())) return fallback;
  const auto v = req.get_param_value(key.c_str());
  const auto x = whole_number(v);
  if (!x) throw HttpError(400, "'" + key + "=" + v + "' is not a whole number");
  return *x;
}

}  // namespace

struct Server::Impl {
  ServeOptions o;
  std::unique_ptr<Catalog> catalog;
  std::unique_ptr<tasks::HoiGpt> model;
  std::string model_problem;  // why the tasks are unavailable ("" when they are)
  std::unique_ptr<objects::ObjectLibrary> model_objects;
  JobQueue queue;
  httplib::Server http;
  int port = 0;
  std::mutex mu;
  std::map<std::string, std::shared_ptr<const std::vector<uint8_t>>> generated;
  std::vector<std::string> generated_order;
  int64_t generated_count = 0;
  std::map<std::string, fs::path> vendor;  // served name -> file (a fixed list: nothing else is read)

  explicit Impl(ServeOptions opt) : o(std::move(opt)), queue(o.queue) {
    catalog = std::make_unique<Catalog>(o.data);
    if (o.model.empty()) {
      model_problem = "no model: start the server with --model MODEL (e.g. models/hoigpt-small)";
    } else {
      try {
        model = std::make_unique<tasks::HoiGpt>(tasks::HoiGpt::load(o.model));
        model_objects = std::make_unique<objects::ObjectLibrary>(objects::dataset_library_options(o.model));
      } catch (const Error& e) {
        model_problem = std::string("the model did not load: ") + e.what();
      }
    }
    const fs::path dir = o.vendor_dir.empty() ? fs::path(assets_dir()) / "three" : fs::path(o.vendor_dir);
    vendor = {{"three.module.js", dir / "three.module.js"},
              {"addons/loaders/GLTFLoader.js", dir / "addons" / "loaders" / "GLTFLoader.js"},
              {"addons/controls/OrbitControls.js", dir / "addons" / "controls" / "OrbitControls.js"},
              {"addons/utils/BufferGeometryUtils.js", dir / "addons" / "utils" / "BufferGeometryUtils.js"}};
    routes();
  }

  // Runs `fn`, turning HttpError, NotFound and hoi::Error into JSON answers.
  template <typename F>
  httplib::Server::Handler handle(F fn) {
    return [this, fn](const httplib::Request& req, httplib::Response& res) {
      const auto t0 = std::chrono::steady_clock::now();
      try {
        fn(req, res);
      } catch (const HttpError& e) {
        send_json(res, {{"error", e.what()}}, e.status);
      } catch (const NotFound& e) {
        send_json(res, {{"error", e.what()}}, 404);
      } catch (const Error& e) {
        send_json(res, {{"error", e.what()}}, 400);
      } catch (const std::exception& e) {
        send_json(res, {{"error", std::string("internal error: ") + e.what()}}, 500);
      }
      if (o.log)
        *o.log << "serve: " << req.method << " " << req.path << " " << (res.status == -1 ? 200 : res.status) << " "
               << std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() << " s\n";
    };
  }

  // Runs a task on the bounded queue and waits for it; 503 when the queue is full or no model.
  void run_task(const std::function<void()>& job) {
    if (!model) throw HttpError(503, "the tasks are unavailable: " + model_problem);
    auto f = queue.submit(job);
    if (!f)
      throw HttpError(503, "busy: " + std::to_string(o.queue) + " tasks are already waiting or running; retry in a moment");
    f->get();  // rethrows the job's error
  }

  // A generated sequence kept for GET /api/generated/<id>.glb, with what it measures.
  json keep(const data::HoiSequence& seq) {
    check(model_objects->contains(seq.object), "the model generated object '" + seq.object +
                                                   "', which its object library lacks; it cannot be drawn");
    const auto& object = *model_objects->get(seq.object);
    const auto& drawing = catalog->drawing();
    auto bytes = std::make_shared<const std::vector<uint8_t>>(drawing.glb(seq, object));
    json j{{"frames", seq.n_frames()}, {"fps", seq.fps}, {"object", seq.object}};
    j.update(drawing.contact(seq, object));
    std::lock_guard<std::mutex> lock(mu);
    const std::string id = "gen" + std::to_string(generated_count++);
    generated[id] = bytes;
    generated_order.push_back(id);
    if (generated_order.size() > kGeneratedKept) {
      generated.erase(generated_order.front());
      generated_order.erase(generated_order.begin());
    }
    j["id"] = id;
    j["glb"] = "/api/generated/" + id + ".glb";
    return j;
  }

  void routes() {
    http.set_payload_max_length(o.max_body_bytes);
    // Errors httplib answers itself (unknown routes, 413) get a JSON body too.
    http.set_error_handler([this](const httplib::Request& req, httplib::Response& res) {
      if (!res.body.empty()) return;
      const std::string msg = res.status == 404   ? "no route " + req.method + " " + req.path + "; see GET /api/status"
                              : res.status == 413 ? "the request body is larger than " +
                                                        std::to_string(o.max_body_bytes) + " bytes"
                                                  : "HTTP " + std::to_string(res.status);
      send_json(res, {{"error", msg}}, res.status);
    });
    http.Get("/", handle([](const httplib::Request&, httplib::Response& res) {
      res.set_content(page_html(), "text/html; charset=utf-8");
    }));
    http.Get("/app.js", handle([](const httplib::Request&, httplib::Response& res) {
      res.set_content(page_js(), "text/javascript; charset=utf-8");
    }));
    http.Get(R"(/vendor/(.+))", handle([this](const httplib::Request& req, httplib::Response& res) {
      auto it = vendor.find(req.matches[1].str());
      if (it == vendor.end()) throw NotFound("no vendor file '" + req.matches[1].str() + "'");
      std::error_code ec;
      if (!fs::exists(it->second, ec))
        throw NotFound("'" + it->second.string() + "' is missing: run `make setup` to fetch three.js");
      res.set_content(read_file(it->second.string()), "text/javascript; charset=utf-8");
    }));
    http.Get("/api/status", handle([this](const httplib::Request&, httplib::Response& res) {
      json j{{"datasets", catalog->datasets().size()},
             {"tasks", model != nullptr},
             {"queue", {{"capacity", o.queue}, {"pending", queue.pending()}}},
             {"limits",
              {{"text_chars", o.max_text_chars}, {"seconds", o.max_seconds}, {"samples", o.max_samples},
               {"body_bytes", o.max_body_bytes}}}};
      if (model) j["model"] = o.model;
      else j["tasks_unavailable"] = model_problem;
      send_json(res, j);
    }));
    http.Get("/api/datasets", handle([this](const httplib::Request&, httplib::Response& res) {
      send_json(res, catalog->datasets());
    }));
    http.Get(R"(/api/datasets/([^/]+)/sequences)", handle([this](const httplib::Request& req, httplib::Response& res) {
      Page p;
      p.offset = query_int(req, "offset", 0);
      p.limit = query_int(req, "limit", 50);
      if (p.offset < 0) throw HttpError(400, "offset must be 0 or more");
      if (p.limit < 1 || p.limit > 500) throw HttpError(400, "limit must be from 1 to 500");
      p.query = req.has_param("q") ? req.get_param_value("q") : "";
      p.split = req.has_param("split") ? req.get_param_value("split") : "";
      if (p.query.size() > o.max_text_chars) throw HttpError(400, "q is longer than the text limit");
      send_json(res, catalog->sequences(req.matches[1].str(), p));
    }));
    http.Get(R"(/api/datasets/([^/]+)/sequences/([^/]+)\.glb)",
             handle([this](const httplib::Request& req, httplib::Response& res) {
               auto bytes = catalog->glb(req.matches[1].str(), req.matches[2].str());
               res.set_content(std::string(bytes->begin(), bytes->end()), "model/gltf-binary");
             }));
    http.Get(R"(/api/datasets/([^/]+)/sequences/([^/]+))",
             handle([this](const httplib::Request& req, httplib::Response& res) {
               send_json(res, catalog->sequence(req.matches[1].str(), req.matches[2].str()));
             }));
    http.Get(R"(/api/generated/([^/]+)\.glb)", handle([this](const httplib::Request& req, httplib::Response& res) {
      std::shared_ptr<const std::vector<uint8_t>> bytes;
      {
        std::lock_guard<std::mutex> lock(mu);
        auto it = generated.find(req.matches[1].str());
        if (it == generated.end())
          throw NotFound("no generated sequence '" + req.matches[1].str() + "' (the last " +
                         std::to_string(kGeneratedKept) + " are kept)");
        bytes = it->second;
      }
      res.set_content(std::string(bytes->begin(), bytes->end()), "model/gltf-binary");
    }));
    http.Post("/api/generate", handle([this](const httplib::Request& req, httplib::Response& res) {
      const auto body = parse_body(req);
      tasks::T2HoiRequest r;
      r.text = string_field(body, "text");
      if (r.text.find_first_not_of(" \t\r\n") == std::string::npos)
        throw HttpError(400, "\"text\" is empty; type a sentence, e.g. \"The right hand picks up the mug.\"");
      if (r.text.size() > o.max_text_chars)
        throw HttpError(400, "\"text\" is longer than " + std::to_string(o.max_text_chars) + " characters");
      r.seconds = number_field(body, "seconds", 0, 0, o.max_seconds);
      tasks::TaskOptions t;
      t.samples = static_cast<int>(number_field(body, "samples", 1, 1, o.max_samples));
      t.seed = static_cast<uint64_t>(number_field(body, "seed", 0, 0, 1e9));
      t.do_sample = true;  // what `hoigpt generate` does: temperature 1, the 50 most likely tokens
      t.top_k = 50;
      json out{{"text", r.text}, {"sequences", json::array()}};
      run_task([&] {
        for (const auto& seq : model->generate(r, t)) out["sequences"].push_back(keep(seq));
      });
      send_json(res, out);
    }));
    http.Post("/api/caption", handle([this](const httplib::Request& req, httplib::Response& res) {
      const auto body = parse_body(req);
      const auto seq = catalog->load(string_field(body, "dataset"), string_field(body, "id"));
      json out;
      run_task([&] { out["captions"] = model->caption(seq); });
      send_json(res, out);
    }));
    http.Post("/api/complete", handle([this](const httplib::Request& req, httplib::Response& res) {
      const auto body = parse_body(req);
      const auto name = string_field(body, "task");
      if (name != "predict" && name != "interpolate" && name != "handgen")
        throw HttpError(400, "\"task\" must be predict, interpolate or handgen, not '" + name + "'");
      const auto seq = catalog->load(string_field(body, "dataset"), string_field(body, "id"));
      json out{{"task", name}, {"sequences", json::array()}};
      run_task([&] {
        tasks::TaskOptions t;
        t.do_sample = true;
        t.top_k = 50;
        for (const auto& s : model->complete(tasks::task_from_name(name), seq, t)) out["sequences"].push_back(keep(s));
      });
      send_json(res, out);
    }));
  }
};

Server::Server(ServeOptions options) : impl_(std::make_unique<Impl>(std::move(options))) {}
Server::~Server() { stop(); }

int Server::bind() {
  auto& i = *impl_;
  const int port = i.o.port == 0 ? i.http.bind_to_any_port(i.o.host.c_str())
                                 : (i.http.bind_to_port(i.o.host.c_str(), i.o.port) ? i.o.port : -1);
  check(port > 0, "serve: cannot listen on " + i.o.host + ":" + std::to_string(i.o.port) +
                      " (in use, or not an address of this machine); pass another --port or --host");
  i.port = port;
  return port;
}

void Server::listen() { impl_->http.listen_after_bind(); }
void Server::stop() {
  if (impl_) impl_->http.stop();
}

}  // namespace hoi::serve
#else
namespace hoi::serve {
struct Server::Impl {};
Server::Server(ServeOptions) {
  throw Error("this build has no cpp-httplib: install libcpp-httplib-dev (`make setup` does) and rebuild");
}
Server::~Server() = default;
int Server::bind() { return 0; }
void Server::listen() {}
void Server::stop() {}
}  // namespace hoi::serve
#endif
