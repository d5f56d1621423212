#include "emloc/http/http_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <exception>
#include <list>
#include <vector>

namespace emloc::http {
namespace {

using Clock = std::chrono::steady_clock;

bool SetNonBlocking(int fd) {
  const int flags = ::fcntl(fd, F_GETFL, 0);
  return flags >= 0 && ::fcntl(fd, F_SETFL, flags | O_NONBLOCK) == 0;
}

std::string SystemError(const std::string& what) { return what + ": " + std::strerror(errno); }

// One connection: reads the request head, then writes one response and closes.
struct Connection {
  int fd = -1;
  Clock::time_point deadline;  // request deadline while reading, write deadline after
  std::string in;
  std::string out;
  size_t written = 0;
  bool responding = false;
  bool draining = false;  // response sent and write side shut; discarding what the client still sends
};

std::string Serialize(const HttpResponse& r, bool head_only) {
  std::string s = "HTTP/1.1 " + std::to_string(r.status) + " " + StatusText(r.status) + "\r\n";
  s += "Content-Type: " + r.content_type + "\r\n";
  s += "Content-Length: " + std::to_string(r.body.size()) + "\r\n";
  // Live documents: the browser must ask again, never show a cached state.
  s += "Cache-Control: no-store\r\nConnection: close\r\n\r\n";
  if (!head_only) s += r.body;
  return s;
}

HttpResponse ErrorResponse(int status, const std::string& why) {
  return HttpResponse{status, "text/plain; charset=utf-8",
                      std::to_string(status) + " " + StatusText(status) + ": " + why + "\n"};
}

}  // namespace

bool HttpServerOptions::Check(std::string* error) const {
  in_addr addr{};
  if (::inet_pton(AF_INET, bind_address.c_str(), &addr) != 1) {
    *error = "bind_address '" + bind_address + "' is not an IPv4 address";
    return false;
  }
  if (port < 0 || port > 65535) {
    *error = "port " + std::to_string(port) + " is not in 0..65535";
    return false;
  }
  if (max_request_bytes < 64) {
    *error = "max_request_bytes must be >= 64";
    return false;
  }
  if (request_timeout_ms <= 0 || write_timeout_ms <= 0) {
    *error = "request_timeout_ms and write_timeout_ms must be positive";
    return false;
  }
  if (max_clients <= 0) {
    *error = "max_clients must be positive";
    return false;
  }
  return true;
}

const char* StatusText(int status) {
  switch (status) {
    case 200: return "OK";
    case 400: return "Bad Request";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 408: return "Request Timeout";
    case 431: return "Request Header Fields Too Large";
    case 500: return "Internal Server Error";
    case 503: return "Service Unavailable";
    case 505: return "HTTP Version Not Supported";
    default: return "Unknown";
  }
}

int ParseRequestHead(const std::string& head, HttpRequest* request, std::string* why) {
  const size_t eol = head.find("\r\n");
  const std::string line = head.substr(0, eol);
  const size_t sp1 = line.find(' ');
  const size_t sp2 = sp1 == std::string::npos ? std::string::npos : line.find(' ', sp1 + 1);
  if (sp1 == std::string::npos || sp2 == std::string::npos || line.find(' ', sp2 + 1) != std::string::npos ||
      sp1 == 0 || sp2 == sp1 + 1) {
    *why = "request line must be '<method> <path> HTTP/1.x'";
    return 400;
  }
  const std::string method = line.substr(0, sp1);
  const std::string target = line.substr(sp1 + 1, sp2 - sp1 - 1);
  const std::string version = line.substr(sp2 + 1);
  for (char c : line) {
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) == 0x7f) {
      *why = "control character in the request line";
      return 400;
    }
  }
  if (version.rfind("HTTP/", 0) != 0) {
    *why = "request line must end with HTTP/1.x";
    return 400;
  }
  if (version != "HTTP/1.1" && version != "HTTP/1.0") {
    *why = "only HTTP/1.0 and HTTP/1.1 are served, not " + version;
    return 505;
  }
  if (target.empty() || target[0] != '/') {
    *why = "the path must start with '/'";
    return 400;
  }
  if (method != "GET" && method != "HEAD") {
    *why = "method " + method + " not allowed (GET and HEAD only)";
    return 405;
  }
  const size_t q = target.find('?');
  request->method = method;
  request->path = target.substr(0, q);
  request->query = q == std::string::npos ? "" : target.substr(q + 1);
  return 0;
}

bool HttpServer::Start(const HttpServerOptions& options, HttpHandler handler, std::string* error) {
  if (running()) {
    *error = "http server already running on port " + std::to_string(port_);
    return false;
  }
  if (!options.Check(error)) return false;
  if (!handler) {
    *error = "http server needs a handler";
    return false;
  }
  const std::string where = options.bind_address + ":" + std::to_string(options.port);
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) {
    *error = SystemError("http: socket for " + where);
    return false;
  }
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(options.port));
  ::inet_pton(AF_INET, options.bind_address.c_str(), &addr.sin_addr);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    *error = SystemError("http: cannot bind " + where);
    ::close(fd);
    return false;
  }
  if (::listen(fd, 64) != 0 || !SetNonBlocking(fd)) {
    *error = SystemError("http: cannot listen on " + where);
    ::close(fd);
    return false;
  }
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  if (::pipe2(wake_pipe_, O_CLOEXEC | O_NONBLOCK) != 0) {
    *error = SystemError("http: pipe");
    ::close(fd);
    return false;
  }
  options_ = options;
  handler_ = std::move(handler);
  listen_fd_ = fd;
  port_ = ntohs(addr.sin_port);
  thread_ = std::thread([this] { Serve(); });
  return true;
}

void HttpServer::Stop() {
  if (!thread_.joinable()) return;
  const char c = 'x';
  while (::write(wake_pipe_[1], &c, 1) < 0 && errno == EINTR) {
  }
  thread_.join();
  ::close(listen_fd_);
  ::close(wake_pipe_[0]);
  ::close(wake_pipe_[1]);
  listen_fd_ = -1;
  wake_pipe_[0] = wake_pipe_[1] = -1;
  port_ = 0;
}

void HttpServer::Serve() {
  std::list<Connection> connections;
  std::vector<pollfd> fds;
  auto respond = [this](Connection& c, const HttpResponse& r, bool head_only) {
    c.out = Serialize(r, head_only);
    c.written = 0;
    c.responding = true;
    c.deadline = Clock::now() + std::chrono::milliseconds(options_.write_timeout_ms);
    (r.status < 400 ? stats_.served : stats_.rejected)++;
  };
  for (;;) {
    fds.clear();
    fds.push_back({wake_pipe_[0], POLLIN, 0});
    fds.push_back({listen_fd_, POLLIN, 0});
    for (const Connection& c : connections) {
      fds.push_back({c.fd, static_cast<short>(c.responding && !c.draining ? POLLOUT : POLLIN), 0});
    }
    // Wake at the nearest deadline so a silent client is timed out even when nothing happens.
    auto now = Clock::now();
    int timeout_ms = 1000;
    for (const Connection& c : connections) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(c.deadline - now).count() + 1;
      timeout_ms = std::max(0, std::min<int>(timeout_ms, static_cast<int>(left)));
    }
    const int n = ::poll(fds.data(), fds.size(), timeout_ms);
    if (n < 0 && errno != EINTR) break;  // cannot happen with valid descriptors
    if (fds[0].revents) break;            // Stop()
    now = Clock::now();

    size_t i = 2;
    for (auto it = connections.begin(); it != connections.end(); ++i) {
      Connection& c = *it;
      const short revents = fds[i].revents;
      bool close_it = false;
      if (c.draining) {
        char buf[4096];
        if (revents) {
          const ssize_t got = ::recv(c.fd, buf, sizeof(buf), 0);
          if (got == 0 || (got < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) close_it = true;
        }
        if (now >= c.deadline) close_it = true;
      } else if (!c.responding && (revents & (POLLIN | POLLHUP | POLLERR))) {
        char buf[4096];
        const ssize_t got = ::recv(c.fd, buf, sizeof(buf), 0);
        if (got > 0) {
          c.in.append(buf, static_cast<size_t>(got));
          const size_t end = c.in.find("\r\n\r\n");
          if (end != std::string::npos && end + 4 <= options_.max_request_bytes) {
            HttpRequest request;
            std::string why;
            const int status = ParseRequestHead(c.in.substr(0, end + 2), &request, &why);
            if (status != 0) {
              respond(c, ErrorResponse(status, why), false);
            } else {
              std::optional<HttpResponse> response;
              try {
                response = handler_(request);
                if (!response) response = ErrorResponse(404, "no document at " + request.path);
              } catch (const std::exception& e) {
                response = ErrorResponse(500, std::string("handler failed: ") + e.what());
              } catch (...) {
                response = ErrorResponse(500, "handler failed");
              }
              respond(c, *response, request.method == "HEAD");
            }
          } else if (c.in.size() > options_.max_request_bytes) {
            respond(c, ErrorResponse(431, "request head larger than " + std::to_string(options_.max_request_bytes) +
                                              " bytes"), false);
          }
        } else if (got == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
          close_it = true;  // the client went away before a whole request
          ++stats_.dropped;
        }
      } else if (c.responding && (revents & (POLLOUT | POLLHUP | POLLERR))) {
        const ssize_t sent = ::send(c.fd, c.out.data() + c.written, c.out.size() - c.written, MSG_NOSIGNAL);
        if (sent > 0) {
          c.written += static_cast<size_t>(sent);
          if (c.written == c.out.size()) {
            // Half-close and read what the client still sends (an oversized head, say) for a
            // moment: closing with unread input would reset the connection and could destroy the
            // response before the client has read it.
            ::shutdown(c.fd, SHUT_WR);
            c.draining = true;
            c.deadline = now + std::chrono::milliseconds(500);
          }
        } else if (sent < 0 && errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR) {
          close_it = true;
          ++stats_.dropped;
        }
      }
      if (!close_it && !c.draining && now >= c.deadline) {
        if (!c.responding) {
          respond(c, ErrorResponse(408, "no complete request within " + std::to_string(options_.request_timeout_ms) +
                                            " ms"), false);
        } else {
          close_it = true;  // the client does not read its response
          ++stats_.dropped;
        }
      }
      if (close_it) {
        ::close(c.fd);
        it = connections.erase(it);
      } else {
        ++it;
      }
    }

    if (fds[1].revents & POLLIN) {
      for (;;) {
        const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd < 0) break;  // EAGAIN: accepted all pending; other errors: try on the next wake
        ++stats_.accepted;
        Connection c;
        c.fd = fd;
        c.deadline = Clock::now() + std::chrono::milliseconds(options_.request_timeout_ms);
        if (static_cast<int>(connections.size()) >= options_.max_clients) {
          respond(c, ErrorResponse(503, "more than " + std::to_string(options_.max_clients) + " open connections"), false);
        }
        connections.push_back(std::move(c));
      }
    }
  }
  for (Connection& c : connections) ::close(c.fd);
}

}  // namespace emloc::http
