#include "hoi/tasks/object_match.h"

#include <algorithm>
#include <cctype>
#include <cstddef>

#include "hoi/core/error.h"
#include "hoi/synth/script.h"

namespace hoi::tasks {

namespace {

struct Word {
  std::string text;  // lower case
  size_t begin = 0;  // byte range in the original text
  size_t end = 0;
};

// Runs of letters and digits (bytes >= 0x80 count as letters, so UTF-8 words stay whole), lower-cased.
std::vector<Word> words_of(const std::string& text) {
  std::vector<Word> out;
  auto is_word = [](unsigned char c) { return c >= 0x80 || std::isalnum(c); };
  for (size_t i = 0; i < text.size();) {
    if (!is_word(static_cast<unsigned char>(text[i]))) {
      ++i;
      continue;
    }
    Word w;
    w.begin = i;
    while (i < text.size() && is_word(static_cast<unsigned char>(text[i])))
      w.text += static_cast<char>(std::tolower(static_cast<unsigned char>(text[i++])));
    w.end = i;
    out.push_back(std::move(w));
  }
  return out;
}

struct Match {
  size_t object = 0;  // index into names
  size_t first = 0;   // first and last word of the text it covers
  size_t last = 0;
  size_t length = 0;  // bytes of text it covers
};

// Where the phrase (display or library name) occurs in `text` as whole words, its last word also
// with a plural "s" / "es".
void find_phrase(const std::vector<Word>& text, const std::vector<Word>& phrase, size_t object,
                 std::vector<Match>& out) {
  if (phrase.empty() || phrase.size() > text.size()) return;
  const std::string& tail = phrase.back().text;
  for (size_t i = 0; i + phrase.size() <= text.size(); ++i) {
    bool hit = true;
    for (size_t k = 0; hit && k + 1 < phrase.size(); ++k) hit = text[i + k].text == phrase[k].text;
    const std::string& last = text[i + phrase.size() - 1].text;
    hit = hit && (last == tail || last == tail + "s" || last == tail + "es");
    if (hit) {
      const size_t j = i + phrase.size() - 1;
      out.push_back({object, i, j, text[j].end - text[i].begin});
    }
  }
}

// Every whole-word mention of an object in `words` (its display or library name) that no longer
// mention covers: a match inside a longer one is not a mention of its own ("bottle" in "water
// bottle").
std::vector<Match> mentions(const std::vector<Word>& words, const std::vector<ObjectName>& names) {
  std::vector<Match> matches;
  for (size_t o = 0; o < names.size(); ++o) {
    find_phrase(words, words_of(names[o].display), o, matches);
    if (names[o].name != names[o].display) find_phrase(words, words_of(names[o].name), o, matches);
  }
  std::vector<Match> out;
  for (const auto& m : matches) {
    const bool covered = std::any_of(matches.begin(), matches.end(), [&](const Match& other) {
      return other.first <= m.first && m.last <= other.last && other.length > m.length;
    });
    if (!covered) out.push_back(m);
  }
  return out;
}

std::string sorted_names(const std::vector<ObjectName>& names) {
  std::vector<std::string> n;
  for (const auto& o : names) n.push_back(o.name);
  std::sort(n.begin(), n.end());
  std::string s;
  for (const auto& x : n) s += (s.empty() ? "" : ", ") + x;
  return s;
}

}  // namespace

std::vector<ObjectName> object_names(const objects::ObjectLibrary& library) {
  std::vector<ObjectName> out;
  for (const auto& name : library.names()) {
    const auto object = library.get(name);
    const auto size = object->rest_size();
    const auto traits = synth::object_traits(name, object->articulated(), std::max({size.x, size.y, size.z}));
    const auto own = library.user_display(name);
    out.push_back({name, own.empty() ? traits.display : own});
  }
  return out;
}

std::optional<std::string> match_object(const std::string& text, const std::vector<ObjectName>& names) {
  std::vector<size_t> named;
  for (const auto& m : mentions(words_of(text), names))
    if (std::find(named.begin(), named.end(), m.object) == named.end()) named.push_back(m.object);
  if (named.empty()) return std::nullopt;
  if (named.size() > 1) {
    std::string both;
    for (size_t o : named) both += (both.empty() ? "'" : ", '") + names[o].name + "'";
    throw Error("\"" + text + "\" names more than one object (" + both +
                "); pass --object NAME to say which one the interaction is with");
  }
  return names[named.front()].name;
}

std::string name_the_object(const std::string& text, const std::string& object, const std::vector<ObjectName>& names) {
  const auto own = std::find_if(names.begin(), names.end(), [&](const ObjectName& o) { return o.name == object; });
  check(own != names.end(), "name_the_object: '" + object + "' is not among the library's objects");
  const auto words = words_of(text);
  const size_t self = static_cast<size_t>(own - names.begin());
  std::vector<Match> other;  // mentions of another object, one per place
  for (const auto& m : mentions(words, names)) {
    const bool taken = std::any_of(other.begin(), other.end(), [&](const Match& o) { return o.first == m.first; });
    if (m.object != self && !taken) other.push_back(m);
  }
  std::sort(other.begin(), other.end(), [](const Match& a, const Match& b) { return a.first > b.first; });
  const std::string& display = own->display;
  const bool vowel = !display.empty() && std::string("aeiou").find(static_cast<char>(
                                             std::tolower(static_cast<unsigned char>(display[0])))) != std::string::npos;
  std::string out = text;
  for (const auto& m : other) {  // from the end, so earlier byte offsets stay valid
    const size_t begin = words[m.first].begin;
    std::string name = display;
    if (std::isupper(static_cast<unsigned char>(out[begin])) && !name.empty())
      name[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(name[0])));
    out.replace(begin, words[m.last].end - begin, name);
    if (m.first > 0 && (words[m.first - 1].text == "a" || words[m.first - 1].text == "an")) {
      const auto& article = words[m.first - 1];
      std::string fixed = vowel ? "an" : "a";
      if (std::isupper(static_cast<unsigned char>(out[article.begin]))) fixed[0] = 'A';
      out.replace(article.begin, article.end - article.begin, fixed);
    }
  }
  return out;
}

std::string require_object(const std::string& text, const std::vector<ObjectName>& names) {
  auto found = match_object(text, names);
  check(found.has_value(),
        "\"" + text + "\" names no known object; name one of: " + sorted_names(names) + ", or pass --object NAME");
  return *found;
}

}  // namespace hoi::tasks
