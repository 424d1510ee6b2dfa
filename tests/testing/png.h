// A minimal PNG decoder for test screenshots: 8-bit RGB or RGBA,
// non-interlaced (what Chromium writes). zlib inflates the IDAT stream.
#pragma once

#include <zlib.h>

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

namespace armcal::testing {

struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;  // width·height·3
};

inline uint32_t BigEndian32(const uint8_t* p) {
  return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3];
}

/// Decodes `data`; false (with *why) for anything else.
inline bool DecodePng(const std::string& data, Image* image, std::string* why) {
  const auto* bytes = reinterpret_cast<const uint8_t*>(data.data());
  if (data.size() < 8 || data.compare(0, 8, "\x89PNG\r\n\x1a\n") != 0) {
    *why = "not a PNG";
    return false;
  }
  size_t pos = 8;
  int channels = 0;
  std::string idat;
  while (pos + 8 <= data.size()) {
    const uint32_t length = BigEndian32(bytes + pos);
    const std::string type = data.substr(pos + 4, 4);
    const uint8_t* body = bytes + pos + 8;
    if (pos + 12 + length > data.size()) break;
    if (type == "IHDR") {
      image->width = static_cast<int>(BigEndian32(body));
      image->height = static_cast<int>(BigEndian32(body + 4));
      const int depth = body[8], colour = body[9], interlace = body[12];
      if (depth != 8 || (colour != 2 && colour != 6) || interlace != 0) {
        *why = "unsupported PNG layout";
        return false;
      }
      channels = colour == 2 ? 3 : 4;
    } else if (type == "IDAT") {
      idat.append(reinterpret_cast<const char*>(body), length);
    } else if (type == "IEND") {
      break;
    }
    pos += 12 + length;
  }
  if (!channels || image->width <= 0 || image->height <= 0) {
    *why = "no IHDR";
    return false;
  }
  const size_t stride = static_cast<size_t>(image->width) * channels;
  std::vector<uint8_t> raw((stride + 1) * image->height);
  uLongf raw_size = raw.size();
  if (uncompress(raw.data(), &raw_size, reinterpret_cast<const Bytef*>(idat.data()), idat.size()) !=
          Z_OK ||
      raw_size != raw.size()) {
    *why = "bad IDAT stream";
    return false;
  }
  std::vector<uint8_t> pixels(stride * image->height);
  for (int y = 0; y < image->height; ++y) {
    const uint8_t filter = raw[y * (stride + 1)];
    const uint8_t* in = &raw[y * (stride + 1) + 1];
    uint8_t* out = &pixels[y * stride];
    const uint8_t* up = y ? &pixels[(y - 1) * stride] : nullptr;
    for (size_t i = 0; i < stride; ++i) {
      const int a = i >= static_cast<size_t>(channels) ? out[i - channels] : 0;
      const int b = up ? up[i] : 0;
      const int c = (up && i >= static_cast<size_t>(channels)) ? up[i - channels] : 0;
      int v = in[i];
      switch (filter) {
        case 0:
          break;
        case 1:
          v += a;
          break;
        case 2:
          v += b;
          break;
        case 3:
          v += (a + b) / 2;
          break;
        case 4: {
          const int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
          v += (pa <= pb && pa <= pc) ? a : (pb <= pc ? b : c);
          break;
        }
        default:
          *why = "bad filter";
          return false;
      }
      out[i] = static_cast<uint8_t>(v);
    }
  }
  image->rgb.resize(static_cast<size_t>(image->width) * image->height * 3);
  for (size_t p = 0; p < static_cast<size_t>(image->width) * image->height; ++p) {
    for (int k = 0; k < 3; ++k) image->rgb[3 * p + k] = pixels[p * channels + k];
  }
  return true;
}

}  // namespace armcal::testing
