// The HTTP server over real loopback sockets: documents, 404, malformed and oversized requests,
// methods other than GET, a client that connects and sends nothing (timed out without blocking
// the others), a handler that throws, a port already in use.

#include "emloc/http/http_server.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <stdexcept>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "tests/testing/test_env.h"

namespace emloc::http {
namespace {

using Clock = std::chrono::steady_clock;

// Everything the server sends until it closes, or until `timeout` passes.
std::string ReadAll(int fd, std::chrono::milliseconds timeout = std::chrono::milliseconds(5000)) {
  std::string out;
  const auto end = Clock::now() + timeout;
  for (;;) {
    const int left = static_cast<int>(std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now()).count());
    if (left <= 0) break;
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, left) <= 0) break;
    char buf[4096];
    const ssize_t got = ::recv(fd, buf, sizeof(buf), 0);
    if (got <= 0) break;
    out.append(buf, static_cast<size_t>(got));
  }
  return out;
}

std::string Request(int port, const std::string& bytes) {
  const int fd = testing::ConnectLoopback(port);
  if (fd < 0) return "connect failed";
  ::send(fd, bytes.data(), bytes.size(), MSG_NOSIGNAL);
  std::string out = ReadAll(fd);
  ::close(fd);
  return out;
}

std::string StatusLine(const std::string& response) { return response.substr(0, response.find("\r\n")); }

std::optional<HttpResponse> Documents(const HttpRequest& r) {
  if (r.path == "/") return HttpResponse{200, "text/html; charset=utf-8", "<p>hello</p>"};
  if (r.path == "/echo") return HttpResponse{200, "text/plain", "query=" + r.query};
  if (r.path == "/throw") throw std::runtime_error("boom");
  return std::nullopt;
}

class HttpServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    options_.request_timeout_ms = 500;
    std::string error;
    ASSERT_TRUE(server_.Start(options_, Documents, &error)) << error;
    ASSERT_GT(server_.port(), 0);
  }
  HttpServerOptions options_;
  HttpServer server_;
};

TEST_F(HttpServerTest, ServesDocumentsAnd404) {
  const std::string ok = Request(server_.port(), "GET / HTTP/1.1\r\nHost: localhost\r\n\r\n");
  EXPECT_EQ(StatusLine(ok), "HTTP/1.1 200 OK");
  EXPECT_NE(ok.find("Content-Type: text/html; charset=utf-8\r\n"), std::string::npos) << ok;
  EXPECT_NE(ok.find("Content-Length: 12\r\n"), std::string::npos) << ok;
  EXPECT_EQ(ok.substr(ok.size() - 12), "<p>hello</p>");
  EXPECT_NE(Request(server_.port(), "GET /echo?a=1&b=2 HTTP/1.0\r\n\r\n").find("query=a=1&b=2"), std::string::npos);
  // HEAD: the headers without the body.
  const std::string head = Request(server_.port(), "HEAD / HTTP/1.1\r\n\r\n");
  EXPECT_EQ(StatusLine(head), "HTTP/1.1 200 OK");
  EXPECT_EQ(head.find("hello"), std::string::npos) << head;
  const std::string missing = Request(server_.port(), "GET /nothing.json HTTP/1.1\r\n\r\n");
  EXPECT_EQ(StatusLine(missing), "HTTP/1.1 404 Not Found");
  EXPECT_NE(missing.find("404 Not Found: no document at /nothing.json\n"), std::string::npos) << missing;
  EXPECT_EQ(StatusLine(Request(server_.port(), "GET /throw HTTP/1.1\r\n\r\n")), "HTTP/1.1 500 Internal Server Error");
}

TEST_F(HttpServerTest, RejectsMalformedRequestsAndOtherMethods) {
  EXPECT_EQ(StatusLine(Request(server_.port(), "hello\r\n\r\n")), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(StatusLine(Request(server_.port(), "GET  / HTTP/1.1\r\n\r\n")), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(StatusLine(Request(server_.port(), "GET relative HTTP/1.1\r\n\r\n")), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(StatusLine(Request(server_.port(), "GET / FTP/1.0\r\n\r\n")), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(StatusLine(Request(server_.port(), std::string("GET /\x01 HTTP/1.1\r\n\r\n"))), "HTTP/1.1 400 Bad Request");
  EXPECT_EQ(StatusLine(Request(server_.port(), "GET / HTTP/2.0\r\n\r\n")), "HTTP/1.1 505 HTTP Version Not Supported");
  const std::string post = Request(server_.port(), "POST / HTTP/1.1\r\nContent-Length: 3\r\n\r\nabc");
  EXPECT_EQ(StatusLine(post), "HTTP/1.1 405 Method Not Allowed");
  EXPECT_NE(post.find("method POST not allowed (GET and HEAD only)"), std::string::npos) << post;
  // Binary garbage without a line end: answered when the bound or the timeout is reached.
  EXPECT_EQ(StatusLine(Request(server_.port(), std::string(100, '\0'))), "HTTP/1.1 408 Request Timeout");
  EXPECT_GE(server_.stats().rejected.load(), 8u);
}

TEST_F(HttpServerTest, RejectsOversizedRequests) {
  // A head larger than max_request_bytes, in one go: 431, and the answer is readable (the server
  // drains the rest rather than resetting the connection).
  const std::string big = "GET / HTTP/1.1\r\nX-Filler: " + std::string(3 * options_.max_request_bytes, 'a') + "\r\n\r\n";
  const std::string response = Request(server_.port(), big);
  EXPECT_EQ(StatusLine(response), "HTTP/1.1 431 Request Header Fields Too Large") << response.substr(0, 200);
  // A head that never ends also hits the bound.
  const std::string endless = "GET / HTTP/1.1\r\n" + std::string(options_.max_request_bytes, 'b');
  EXPECT_EQ(StatusLine(Request(server_.port(), endless)), "HTTP/1.1 431 Request Header Fields Too Large");
  // The server still serves afterwards.
  EXPECT_EQ(StatusLine(Request(server_.port(), "GET / HTTP/1.1\r\n\r\n")), "HTTP/1.1 200 OK");
}

TEST_F(HttpServerTest, SilentClientsDoNotBlockOthers) {
  // A timeout far above what five loopback requests take, even on a loaded machine.
  server_.Stop();
  options_.request_timeout_ms = 3000;
  std::string error;
  ASSERT_TRUE(server_.Start(options_, Documents, &error)) << error;
  // Three clients connect and send nothing (or half a request line), and one does not read.
  const int silent1 = testing::ConnectLoopback(server_.port());
  const int silent2 = testing::ConnectLoopback(server_.port());
  const int partial = testing::ConnectLoopback(server_.port());
  ASSERT_GE(silent1, 0);
  ASSERT_GE(silent2, 0);
  ASSERT_GE(partial, 0);
  ::send(partial, "GET /", 5, MSG_NOSIGNAL);
  // Meanwhile other clients are served at once, well before the silent ones time out.
  const auto start = Clock::now();
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(StatusLine(Request(server_.port(), "GET / HTTP/1.1\r\n\r\n")), "HTTP/1.1 200 OK");
  }
  EXPECT_LT(Clock::now() - start, std::chrono::milliseconds(options_.request_timeout_ms));
  // The silent ones get 408 after request_timeout_ms and are closed.
  for (int fd : {silent1, silent2, partial}) {
    EXPECT_EQ(StatusLine(ReadAll(fd, std::chrono::milliseconds(6000))), "HTTP/1.1 408 Request Timeout");
    ::close(fd);
  }
}

TEST_F(HttpServerTest, ConcurrentClients) {
  std::vector<std::thread> clients;
  std::atomic<int> ok{0};
  for (int t = 0; t < 8; ++t) {
    clients.emplace_back([&] {
      for (int i = 0; i < 10; ++i) {
        if (StatusLine(Request(server_.port(), "GET / HTTP/1.1\r\n\r\n")) == "HTTP/1.1 200 OK") ++ok;
      }
    });
  }
  for (auto& c : clients) c.join();
  EXPECT_EQ(ok.load(), 80);
  EXPECT_EQ(server_.stats().served.load(), 80u);
}

TEST(HttpServerStartTest, ReportsBadOptionsAndBusyPorts) {
  HttpServer first;
  std::string error;
  ASSERT_TRUE(first.Start(HttpServerOptions{}, Documents, &error)) << error;
  HttpServerOptions same;
  same.port = first.port();
  HttpServer second;
  EXPECT_FALSE(second.Start(same, Documents, &error));
  EXPECT_EQ(error, "http: cannot bind 127.0.0.1:" + std::to_string(first.port()) + ": Address already in use");
  EXPECT_FALSE(second.running());
  HttpServerOptions bad;
  bad.bind_address = "localhost";
  EXPECT_FALSE(second.Start(bad, Documents, &error));
  EXPECT_EQ(error, "bind_address 'localhost' is not an IPv4 address");
  bad = HttpServerOptions{};
  bad.port = 70000;
  EXPECT_FALSE(second.Start(bad, Documents, &error));
  EXPECT_FALSE(first.Start(HttpServerOptions{}, Documents, &error));  // already running
  first.Stop();
  first.Stop();  // idempotent
  EXPECT_EQ(first.port(), 0);
}

TEST(HttpServerParseTest, RequestHead) {
  HttpRequest r;
  std::string why;
  EXPECT_EQ(ParseRequestHead("GET /state.json?t=1 HTTP/1.1\r\nHost: x\r\n", &r, &why), 0) << why;
  EXPECT_EQ(r.method, "GET");
  EXPECT_EQ(r.path, "/state.json");
  EXPECT_EQ(r.query, "t=1");
  EXPECT_EQ(ParseRequestHead("DELETE / HTTP/1.1\r\n", &r, &why), 405);
  EXPECT_EQ(ParseRequestHead("GET / HTTP/1.1 extra\r\n", &r, &why), 400);
  EXPECT_EQ(ParseRequestHead("\r\n", &r, &why), 400);
}

}  // namespace
}  // namespace emloc::http
