#pragma once

// Numbers as text, for messages, logs and text files.

#include <string>

namespace emloc::core {

// `value` as printf's %.<significant_digits>g: 6 digits for messages (what an ostream prints by
// default), 17 to write a double that reads back exactly. "nan" / "inf" / "-inf" when not finite.
std::string Num(double value, int significant_digits = 6);

// `value` with `decimals` digits after the point (printf's %.<decimals>f), for tables; "-" when
// not finite.
std::string NumFixed(double value, int decimals);

}  // namespace emloc::core
