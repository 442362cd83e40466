// `hoigpt serve` on loopback: the bounded task queue, every browsing route with paging, search
// and bad input, traversal attempts, oversized bodies, unknown routes, the tasks without a model,
// and a bounded load test.
#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include <atomic>
#include <chrono>
#include <future>
#include <thread>

#include "hoi/data/dataset.h"
#include "hoi/serve/job_queue.h"
#include "hoi/serve/server.h"
#include "test_support.h"
#include "toy_sequences.h"

using namespace hoi;
using nlohmann::json;
using test_support::message_of;

TEST(JobQueue, RunsJobsInOrderAndRefusesWhenFull) {
  serve::JobQueue q(2);
  std::promise<void> release;
  auto gate = release.get_future().share();
  auto a = q.submit([gate] { gate.wait(); });
  auto b = q.submit([] {});
  ASSERT_TRUE(a && b);
  EXPECT_FALSE(q.submit([] {}).has_value()) << "a full queue refuses at once";
  release.set_value();
  a->get();
  b->get();
  auto c = q.submit([] { throw std::runtime_error("the job's own error"); });
  ASSERT_TRUE(c);
  EXPECT_THROW(c->get(), std::runtime_error);
  serve::JobQueue none(0);
  EXPECT_FALSE(none.submit([] {}).has_value());
}

TEST(JobQueue, AFinishedJobHasFreedItsSlot) {
  // A client that sends its next request the moment it has an answer must find the slot free:
  // the queue releases it before the job's future becomes ready.
  serve::JobQueue q(1);
  for (int k = 0; k < 300; ++k) {
    auto f = q.submit([] {});
    ASSERT_TRUE(f) << "job " << k << " was refused by the one before it";
    f->get();
    EXPECT_EQ(q.pending(), 0u) << "job " << k;
  }
  auto failing = q.submit([] { throw std::runtime_error("boom"); });
  ASSERT_TRUE(failing);
  EXPECT_THROW(failing->get(), std::runtime_error);
  EXPECT_EQ(q.pending(), 0u);
}

namespace {

// A served folder of 12 toy sequences, and a server on a free loopback port.
class ServeTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new std::string((test_support::scratch_dir("serve", "toy")).string());
    data::DatasetWriter w(*dir_);
    for (int i = 0; i < 12; ++i) {
      data::SequenceInfo info;
      info.id = (i < 9 ? "train_" : "test_") + std::to_string(i);
      info.split = i < 9 ? "train" : "test";
      info.captions = {i % 3 == 0 ? "Both hands circle the box." : "The right hand waves over the box."};
      w.add(info, test_support::toy_sequence(30 + i, 0.3 * i, "box"));
    }
    w.finish();
  }
  void SetUp() override {
    serve::ServeOptions o;
    o.port = 0;
    o.data = {*dir_};
    o.max_body_bytes = 4096;
    server_ = std::make_unique<serve::Server>(o);
    port_ = server_->bind();
    thread_ = std::thread([this] { server_->listen(); });
  }
  void TearDown() override {
    server_->stop();
    thread_.join();
  }
  httplib::Client client() const {
    httplib::Client c("127.0.0.1", port_);
    c.set_read_timeout(60, 0);
    return c;
  }
  // GET path: status and JSON body (null when not JSON).
  std::pair<int, json> get(const std::string& path) const {
    auto r = client().Get(path.c_str());
    if (!r) return {-1, nullptr};
    return {r->status, json::parse(r->body, nullptr, false)};
  }
  std::pair<int, json> post(const std::string& path, const std::string& body) const {
    auto r = client().Post(path.c_str(), body, "application/json");
    if (!r) return {-1, nullptr};
    return {r->status, json::parse(r->body, nullptr, false)};
  }
  static std::string* dir_;
  std::unique_ptr<serve::Server> server_;
  std::thread thread_;
  int port_ = 0;
};
std::string* ServeTest::dir_ = nullptr;

}  // namespace

TEST_F(ServeTest, StatusAndDatasets) {
  auto [s, j] = get("/api/status");
  ASSERT_EQ(s, 200);
  EXPECT_EQ(j["datasets"], 1);
  EXPECT_EQ(j["tasks"], false);
  EXPECT_NE(j["tasks_unavailable"].get<std::string>().find("--model"), std::string::npos);
  auto [s2, d] = get("/api/datasets");
  ASSERT_EQ(s2, 200);
  ASSERT_EQ(d.size(), 1u);
  EXPECT_EQ(d[0]["name"], "toy");
  EXPECT_EQ(d[0]["sequences"], 12);
  EXPECT_EQ(d[0]["splits"]["test"], 3);
  auto page = client().Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("importmap"), std::string::npos);
  auto js = client().Get("/app.js");
  ASSERT_TRUE(js);
  EXPECT_NE(js->body.find("GLTFLoader"), std::string::npos);
}

TEST_F(ServeTest, SequencesPageSearchAndSplit) {
  auto [s, j] = get("/api/datasets/toy/sequences?offset=0&limit=5");
  ASSERT_EQ(s, 200);
  EXPECT_EQ(j["total"], 12);
  ASSERT_EQ(j["items"].size(), 5u);
  EXPECT_EQ(j["items"][0]["id"], "train_0");
  auto [s2, j2] = get("/api/datasets/toy/sequences?offset=10&limit=5");
  ASSERT_EQ(s2, 200);
  EXPECT_EQ(j2["items"].size(), 2u);
  auto [s3, j3] = get("/api/datasets/toy/sequences?q=CIRCLE");
  ASSERT_EQ(s3, 200);
  EXPECT_EQ(j3["total"], 4);  // i = 0, 3, 6, 9
  auto [s4, j4] = get("/api/datasets/toy/sequences?split=test");
  EXPECT_EQ(j4["total"], 3);
  for (const char* bad : {"/api/datasets/toy/sequences?limit=0", "/api/datasets/toy/sequences?limit=501",
                          "/api/datasets/toy/sequences?offset=-1", "/api/datasets/toy/sequences?offset=x1"}) {
    auto [code, e] = get(bad);
    EXPECT_EQ(code, 400) << bad;
    EXPECT_TRUE(e.contains("error")) << bad;
  }
}

TEST_F(ServeTest, ASequenceAndItsGlb) {
  auto [s, j] = get("/api/datasets/toy/sequences/test_10");
  ASSERT_EQ(s, 200);
  EXPECT_EQ(j["id"], "test_10");
  EXPECT_EQ(j["frames"], 40);
  if (test_support::have_webxr_assets()) {
    ASSERT_TRUE(j.contains("contact_left"));
    EXPECT_EQ(j["contact_left"].size(), 40u);
    auto glb = client().Get("/api/datasets/toy/sequences/test_10.glb");
    ASSERT_TRUE(glb);
    EXPECT_EQ(glb->status, 200);
    EXPECT_EQ(glb->body.substr(0, 4), "glTF");
    EXPECT_EQ(glb->get_header_value("Content-Type"), "model/gltf-binary");
  }
}

TEST_F(ServeTest, UnknownNamesTraversalAndRoutesAreJsonErrors) {
  for (const char* path : {"/api/datasets/nope/sequences", "/api/datasets/toy/sequences/nope",
                           "/api/datasets/toy/sequences/nope.glb", "/api/datasets/..%2F..%2Fetc/sequences",
                           "/api/datasets/toy/sequences/..%2Fmanifest.jsonl", "/api/datasets/toy/sequences/%2Fetc%2Fpasswd",
                           "/vendor/..%2F..%2Fetc%2Fpasswd", "/vendor/%2Fetc%2Fpasswd", "/api/generated/..%2Fx.glb",
                           "/api/nothing", "/etc/passwd"}) {
    auto [code, e] = get(path);
    EXPECT_EQ(code, 404) << path;
    EXPECT_TRUE(e.is_object() && e.contains("error")) << path << ": " << e.dump();
  }
}

TEST_F(ServeTest, BodiesAreCheckedAndTasksNeedAModel) {
  auto [big, e] = post("/api/generate", std::string(5000, ' '));
  EXPECT_EQ(big, 413);
  EXPECT_NE(e["error"].get<std::string>().find("larger than 4096 bytes"), std::string::npos);
  auto [notjson, e2] = post("/api/generate", "{not json");
  EXPECT_EQ(notjson, 400);
  auto [empty, e3] = post("/api/generate", R"({"text": "   "})");
  EXPECT_EQ(empty, 400);
  EXPECT_NE(e3["error"].get<std::string>().find("empty"), std::string::npos);
  auto [longtext, e4] = post("/api/generate", json{{"text", std::string(600, 'a')}}.dump());
  EXPECT_EQ(longtext, 400);
  auto [secs, e5] = post("/api/generate", R"({"text": "Pick up the box.", "seconds": 500})");
  EXPECT_EQ(secs, 400);
  auto [nomodel, e6] = post("/api/generate", R"({"text": "Pick up the box."})");
  EXPECT_EQ(nomodel, 503);
  EXPECT_NE(e6["error"].get<std::string>().find("--model"), std::string::npos);
  auto [cap, e7] = post("/api/caption", R"({"dataset": "toy", "id": "../x"})");
  EXPECT_EQ(cap, 404);
  auto [task, e8] = post("/api/complete", R"({"dataset": "toy", "id": "test_9", "task": "dance"})");
  EXPECT_EQ(task, 400);
}

TEST_F(ServeTest, TwoHundredRequestsOverEightConnectionsAreAllAnswered) {
  std::atomic<int> ok{0}, answered{0};
  std::vector<std::thread> threads;
  for (int c = 0; c < 8; ++c)
    threads.emplace_back([&, c] {
      auto cli = client();
      cli.set_keep_alive(true);
      for (int i = 0; i < 25; ++i) {
        const auto path = "/api/datasets/toy/sequences?limit=3&offset=" + std::to_string((c + i) % 12);
        auto r = cli.Get(path.c_str());
        if (r) {
          ++answered;
          if (r->status == 200) ++ok;
        }
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_EQ(answered.load(), 200);
  EXPECT_EQ(ok.load(), 200);
}

TEST(Serve, BadAddressesAndFoldersAreClearErrors) {
  const auto dir = test_support::scratch_dir("serve", "empty");
  data::DatasetWriter(dir.string()).finish();
  serve::ServeOptions o;
  o.data = {dir.string()};
  o.host = "203.0.113.7";  // not an address of this machine
  o.port = 0;
  serve::Server a(o);
  EXPECT_NE(message_of([&] { a.bind(); }).find("cannot listen on 203.0.113.7:0"), std::string::npos);
  o.host = "127.0.0.1";
  o.data = {(dir / "missing").string()};
  EXPECT_NE(message_of([&] { serve::Server c(o); }).find("missing"), std::string::npos);
}

// The tasks through the shipped model: caption and completion of a served sequence, generation,
// and 503 while a long generation holds the one-place queue.
TEST(ServeWithModel, TasksRunAndAFullQueueAnswers503) {
  if (!test_support::have_webxr_assets()) GTEST_SKIP() << "WebXR hand assets missing: run `make setup`";
  const std::string model = std::string(HOIGPT_TEST_SOURCE_DIR) + "/../models/hoigpt-small";
  const auto dir = test_support::scratch_dir("serve", "tasks");
  {
    data::DatasetWriter w(dir.string());
    data::SequenceInfo info;
    info.id = "test_0";
    info.split = "test";
    info.captions = {"Both hands circle the box."};
    w.add(info, test_support::toy_sequence(40, 0.0, "box"));
    w.finish();
  }
  serve::ServeOptions o;
  o.port = 0;
  o.data = {dir.string()};
  o.model = model;
  o.queue = 1;
  serve::Server server(o);
  const int port = server.bind();
  std::thread t([&] { server.listen(); });
  auto post = [&](const std::string& path, const json& body) {
    httplib::Client c("127.0.0.1", port);
    c.set_read_timeout(1200, 0);  // the 30 s generation below takes minutes under the sanitizers
    auto r = c.Post(path.c_str(), body.dump(), "application/json");
    return r ? std::make_pair(r->status, json::parse(r->body, nullptr, false)) : std::make_pair(-1, json());
  };
  auto [cs, cap] = post("/api/caption", {{"dataset", "tasks"}, {"id", "test_0"}});
  EXPECT_EQ(cs, 200) << cap.dump();
  EXPECT_FALSE(cap["captions"].empty());
  auto [ps, pred] = post("/api/complete", {{"dataset", "tasks"}, {"id", "test_0"}, {"task", "predict"}});
  EXPECT_EQ(ps, 200) << pred.dump();
  ASSERT_EQ(pred["sequences"].size(), 1u);
  EXPECT_EQ(pred["sequences"][0]["frames"], 40);
  httplib::Client c("127.0.0.1", port);
  auto glb = c.Get(pred["sequences"][0]["glb"].get<std::string>().c_str());
  ASSERT_TRUE(glb);
  EXPECT_EQ(glb->body.substr(0, 4), "glTF");
  // A 30 s generation holds the queue; a second request meanwhile is answered 503 at once.
  auto slow = std::async(std::launch::async, [&] {
    return post("/api/generate", {{"text", "The right hand picks up the box."}, {"seconds", 30}});
  });
  for (int k = 0; k < 200; ++k) {  // until the slow one holds the queue
    auto st = c.Get("/api/status");
    if (st && json::parse(st->body)["queue"]["pending"] == 1) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  auto busy = post("/api/generate", {{"text", "Lift the box."}, {"seconds", 1}});
  EXPECT_EQ(busy.first, 503);
  EXPECT_NE(busy.second.value("error", "").find("busy"), std::string::npos) << busy.second.dump();
  auto [gs, gen] = slow.get();
  EXPECT_EQ(gs, 200) << gen.dump();
  ASSERT_EQ(gen["sequences"].size(), 1u);
  EXPECT_EQ(gen["sequences"][0]["frames"], 600);
  server.stop();
  t.join();
}
