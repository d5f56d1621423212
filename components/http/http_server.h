#pragma once

// A small HTTP/1.1 server for local status pages (the monitor's live view): POSIX sockets, one
// thread, GET and HEAD only, one request per connection (every response says
// `Connection: close`). It is not a general web server; it serves a few generated documents to
// a browser on the same machine.
//
//   HttpServerOptions options;            // 127.0.0.1, port 0 = an ephemeral port
//   HttpServer server;
//   if (!server.Start(options, [](const HttpRequest& r) -> std::optional<HttpResponse> {
//         if (r.path == "/") return HttpResponse{200, "text/plain", "hello\n"};
//         return std::nullopt;        // 404
//       }, &error)) ...
//   server.port();                        // the bound port (the chosen one when options.port = 0)
//
// Failure model: Start returns false with one line naming the address and the system error;
// after that nothing throws. A client is served by one poll() loop, so a slow or silent client
// never blocks the others: its request must arrive within `request_timeout_ms` (else 408 and
// close), be at most `max_request_bytes` (else 431), and its response must drain within
// `write_timeout_ms` (else the connection is dropped). At most `max_clients` connections are open;
// further ones get 503. A malformed request line gets 400, a method other than GET / HEAD 405, a
// handler that throws 500; each error body is one line of text saying why.

#include <atomic>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <thread>

namespace emloc::http {

struct HttpServerOptions {
  // IPv4 address to listen on; loopback by default so a page is never exposed by accident.
  std::string bind_address = "127.0.0.1";
  // TCP port; 0 = an ephemeral port chosen by the kernel (HttpServer::port() tells which).
  int port = 0;
  // Request line + headers larger than this get 431 and are closed (GET requests have no body).
  size_t max_request_bytes = 8192;
  // A client must send its whole request within this time (ms) after connecting.
  int request_timeout_ms = 2000;
  // A response must be taken by the client within this time (ms), else the connection is dropped.
  int write_timeout_ms = 5000;
  // Connections open at once; more are answered 503 and closed.
  int max_clients = 32;

  // False with *error naming the first invalid field.
  bool Check(std::string* error) const;
};

struct HttpRequest {
  std::string method;  // "GET" or "HEAD"
  std::string path;    // the target without its query, e.g. "/state.json"
  std::string query;   // after '?', undecoded; empty when absent
};

struct HttpResponse {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::string body;
};

// Returns the response for a request, or nullopt for 404. Called on the server's thread; it may
// throw (the client gets 500).
using HttpHandler = std::function<std::optional<HttpResponse>(const HttpRequest&)>;

// What happened to the requests so far (updated on the server's thread).
struct HttpServerStats {
  std::atomic<uint64_t> accepted{0};    // connections accepted
  std::atomic<uint64_t> served{0};      // responses with status < 400
  std::atomic<uint64_t> rejected{0};    // 4xx / 5xx responses (bad, oversized, slow, 404...)
  std::atomic<uint64_t> dropped{0};     // connections closed without a complete response
};

// Parses a request head (request line and headers up to the blank line). The status to answer
// with (400 / 405 / 505) and *why on failure; 0 and *request on success.
int ParseRequestHead(const std::string& head, HttpRequest* request, std::string* why);

// The reason phrase of a status code ("OK", "Not Found", ...).
const char* StatusText(int status);

class HttpServer {
 public:
  HttpServer() = default;
  ~HttpServer() { Stop(); }
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds, listens and starts the serving thread. False with *error (one line) when the options
  // are invalid, the address does not parse or the port cannot be bound; the server is then not
  // running. False too when it is already running.
  bool Start(const HttpServerOptions& options, HttpHandler handler, std::string* error);
  // Stops the thread and closes every connection; idempotent.
  void Stop();

  bool running() const { return thread_.joinable(); }
  // The bound port (0 when not running).
  int port() const { return port_; }
  const HttpServerStats& stats() const { return stats_; }

 private:
  void Serve();

  HttpServerOptions options_;
  HttpHandler handler_;
  int listen_fd_ = -1;
  int wake_pipe_[2] = {-1, -1};  // Stop() writes to [1] to wake poll()
  int port_ = 0;
  std::thread thread_;
  HttpServerStats stats_;
};

}  // namespace emloc::http
