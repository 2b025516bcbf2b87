// The program of the link_check_<library> targets (CMakeLists.txt): linked
// with one library whole and that library's own link line, it builds only if
// every symbol the library uses comes from a library it links. It is never
// run.
int main() { return 0; }
