/* A minimal JSON reader for the host tests (see json_min.h). */
#include "json_min.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *src;
static int failed;

static void skip(void) { while (*src && isspace((unsigned char)*src)) ++src; }

static jnode *node(jtype type)
{
    jnode *n = calloc(1, sizeof *n);
    if (!n) { fprintf(stderr, "json: out of memory\n"); exit(1); }
    n->type = type;
    return n;
}

static char *string(void)
{
    const char *start = ++src;
    size_t len = 0;
    char *out;
    while (*src && *src != '"') { if (*src == '\\' && src[1]) ++src; ++src; ++len; }
    if (*src != '"') { failed = 1; return NULL; }
    out = malloc(len + 1);
    if (!out) exit(1);
    for (size_t i = 0; start < src; ++i) { if (*start == '\\') ++start; out[i] = *start++; }
    out[len] = '\0';
    ++src;
    return out;
}

static jnode *value(void);

static jnode *list(jtype type, char close)
{
    jnode *n = node(type), **tail = &n->child;
    ++src;
    skip();
    if (*src == close) { ++src; return n; }
    for (;;) {
        char *key = NULL;
        skip();
        if (type == J_OBJ) {
            if (*src != '"') { failed = 1; return n; }
            key = string();
            skip();
            if (*src++ != ':') { failed = 1; return n; }
        }
        jnode *v = value();
        if (failed) return n;
        v->key = key;
        *tail = v;
        tail = &v->next;
        skip();
        if (*src == ',') { ++src; continue; }
        if (*src == close) { ++src; return n; }
        failed = 1;
        return n;
    }
}

static jnode *value(void)
{
    skip();
    if (*src == '{') return list(J_OBJ, '}');
    if (*src == '[') return list(J_ARR, ']');
    if (*src == '"') { jnode *n = node(J_STR); n->str = string(); return n; }
    if (!strncmp(src, "true", 4)) { jnode *n = node(J_BOOL); n->num = 1; src += 4; return n; }
    if (!strncmp(src, "false", 5)) { jnode *n = node(J_BOOL); src += 5; return n; }
    if (!strncmp(src, "null", 4)) { src += 4; return node(J_NULL); }
    char *end;
    jnode *n = node(J_NUM);
    n->num = strtod(src, &end);
    if (end == src) failed = 1;
    src = end;
    return n;
}

jnode *json_parse_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    long size;
    char *text;
    if (!f) { perror(path); return NULL; }
    fseek(f, 0, SEEK_END);
    size = ftell(f);
    fseek(f, 0, SEEK_SET);
    text = malloc((size_t)size + 1);
    if (!text || fread(text, 1, (size_t)size, f) != (size_t)size) { fclose(f); return NULL; }
    fclose(f);
    text[size] = '\0';
    src = text;
    failed = 0;
    jnode *root = value();
    if (failed) { fprintf(stderr, "%s: not the JSON expected near offset %ld\n", path, (long)(src - text)); return NULL; }
    return root;
}

const jnode *json_get(const jnode *obj, const char *key)
{
    for (const jnode *c = obj ? obj->child : NULL; c; c = c->next)
        if (c->key && !strcmp(c->key, key)) return c;
    return NULL;
}

int json_len(const jnode *arr)
{
    int n = 0;
    for (const jnode *c = arr ? arr->child : NULL; c; c = c->next) ++n;
    return n;
}

const jnode *json_at(const jnode *arr, int i)
{
    const jnode *c = arr ? arr->child : NULL;
    while (c && i--) c = c->next;
    return c;
}
